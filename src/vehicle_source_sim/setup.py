from setuptools import find_packages, setup

package_name = 'vehicle_source_sim'

# Name, version, dependencies, extras and console scripts: pyproject.toml (setuptools reads it for
# pip and colcon alike). Here the packages, the data files, which pyproject.toml cannot list, and
# the license and the Python versions (see ../vehicle_estimator/pyproject.toml).
setup(
    license='Apache-2.0',
    python_requires='>=3.10',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
)
