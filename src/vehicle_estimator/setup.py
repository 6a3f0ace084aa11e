from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'vehicle_estimator'
# config/ and launch/ live at the repository root, the estimator_msgs definitions in
# src/estimator_msgs/msg; share/config, share/launch and share/estimator_msgs are symlinks to
# them, so that paths stay inside the package (colcon runs setup.py here, or symlinks these files
# into its build folder with --symlink-install). Installed as <prefix>/share/vehicle_estimator/...
HERE = os.path.dirname(os.path.realpath(__file__))


def shared(pattern):
    return sorted(os.path.relpath(f, HERE) for f in glob(os.path.join(HERE, 'share', pattern)))


# Name, version, dependencies, extras and console scripts: pyproject.toml (setuptools reads it for
# pip and colcon alike). Here the packages, the data files, which pyproject.toml cannot list, and
# the license and the Python versions (pyproject.toml says why).
setup(
    license='Apache-2.0',
    python_requires='>=3.10',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', shared('config/*.yaml')),
        ('share/' + package_name + '/config/noise', shared('config/noise/*.yaml')),
        ('share/' + package_name + '/launch', shared('launch/*.launch.py')),
        # the message definitions of estimator_msgs, for the bags (rosbags type stores) where
        # estimator_msgs itself is not installed: a pip install (bags/typestores.py)
        ('share/' + package_name + '/estimator_msgs/msg', shared('estimator_msgs/*.msg')),
    ],
)
