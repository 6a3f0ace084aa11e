from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'vehicle_estimator'
# config/ and launch/ live at the repository root; share/config and share/launch are symlinks to
# them, so that paths stay inside the package (colcon runs setup.py here, or symlinks these files
# into its build folder with --symlink-install). Installed as <prefix>/share/vehicle_estimator/...
HERE = os.path.dirname(os.path.realpath(__file__))


def shared(pattern):
    return sorted(os.path.relpath(f, HERE) for f in glob(os.path.join(HERE, 'share', pattern)))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', shared('config/*.yaml')),
        ('share/' + package_name + '/config/noise', shared('config/noise/*.yaml')),
        ('share/' + package_name + '/launch', shared('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'numba'],
    zip_safe=True,
    maintainer='vehicle-estimator maintainers',
    maintainer_email='maintainers@users.noreply.example',
    description='Adaptive EKF for combined state and parameter estimation of vehicle handling dynamics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vehicle-estimator = vehicle_estimator.cli:main',
            'ekf_node = vehicle_estimator.nodes.ekf_node:main',
            'recorder = vehicle_estimator.nodes.recorder:main',
            'player = vehicle_estimator.nodes.player:main',
            'demo = vehicle_estimator.nodes.demo:main',
            'monitor = vehicle_estimator.monitor.cli:monitor_main',
            'dashboard = vehicle_estimator.monitor.cli:dashboard_main',
        ],
    },
)
