from setuptools import find_packages, setup

package_name = 'vehicle_source_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'numba'],
    zip_safe=True,
    maintainer='vehicle-estimator maintainers',
    maintainer_email='maintainers@users.noreply.example',
    description='Reference vehicle simulator producing ground truth and sensor signals.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'source-sim = vehicle_source_sim.cli:main',
            'sim_node = vehicle_source_sim.nodes.sim_node:main',
        ],
    },
)
