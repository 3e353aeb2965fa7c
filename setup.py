"""ament_python package radist_ros: `colcon build` on a ROS 2 install, `pip install -e .` here."""

from glob import glob
from xml.etree import ElementTree

from setuptools import find_packages, setup

PACKAGE = 'radist_ros'
# the version lives in package.xml (ROS tools read it there); radist_ros.__version__ reads the
# installed metadata
VERSION = ElementTree.parse('package.xml').getroot().findtext('version')

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        # the interface definitions, for rosbags to register when writing result bags
        ('share/' + PACKAGE + '/msg_defs/msg', glob('msg_defs/msg/*.msg')),
    ],
    # scipy 1.16: least_squares' callback (the adjustment's robust normal form stops by it)
    install_requires=['setuptools', 'numpy', 'opencv-python-headless', 'scipy>=1.16', 'rosbags',
                      'PyYAML', 'matplotlib', 'pillow', 'tqdm', 'mcap', 'threadpoolctl'],
    # radist replay --engine dask: an optional extra, never needed by the node
    extras_require={'dask': ['dask[distributed]>=2024.1']},
    zip_safe=True,
    maintainer='radist developers',
    maintainer_email='radist@example.com',
    description='In-flight radial lens distortion monitor for UAV cameras (Duan et al. 2017).',
    license='Apache-2.0',
    tests_require=['pytest'],
    python_requires='>=3.11',
    entry_points={
        'console_scripts': [
            'radist = radist_ros.cli:run',
            'monitor = radist_ros.ros.node:main',
        ],
    },
)
