"""Packaging of auv_nacfb, laid out like ros2/demos demo_nodes_py."""

import re
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'auv_nacfb'

# --- ROS 2 executables ------------------------------------------------------------------------
# One 'name = auv_nacfb.ros.<module>:main' per node, run by `ros2 run auv_nacfb <name>`
# (setup.cfg puts the scripts in lib/auv_nacfb).
ROS_EXECUTABLES = [
    'plant_sim = auv_nacfb.ros.plant_sim:main',
    'remus_sim = auv_nacfb.ros.remus_sim:main',
    'path_guidance = auv_nacfb.ros.path_guidance:main',
    'nacfb_controller = auv_nacfb.ros.controller_node:main',
    'disturbance_generator = auv_nacfb.ros.disturbance_node:main',
    'bag_recorder = auv_nacfb.ros.bag_recorder:main',
    'foxglove_bridge = auv_nacfb.ros.foxglove_bridge:main',
    'component_container = auv_nacfb.ros.container:main',
]
# ----------------------------------------------------------------------------------------------


def read_version() -> str:
    """Return ``__version__`` from auv_nacfb/__init__.py without importing the package."""
    with open(f'{PACKAGE_NAME}/__init__.py', encoding='utf-8') as init_file:
        match = re.search(r"^__version__ = '([^']+)'$", init_file.read(), re.MULTILINE)
    if match is None:
        raise RuntimeError(f"no __version__ = '...' line in {PACKAGE_NAME}/__init__.py")
    return match.group(1)


def share_files(destination: str, pattern: str) -> list:
    """Return ``[(destination, files)]`` for the files matching ``pattern``, or ``[]``."""
    files = sorted(glob(pattern))
    return [(destination, files)] if files else []


setup(
    name=PACKAGE_NAME,
    version=read_version(),
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE_NAME}']),
        (f'share/{PACKAGE_NAME}', ['package.xml']),
        *share_files(f'share/{PACKAGE_NAME}/config', 'config/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/config/vehicles', 'config/vehicles/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/config', 'config/*.xml'),
        *share_files(f'share/{PACKAGE_NAME}/config/sweeps', 'config/sweeps/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/config/scenarios', 'config/scenarios/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/config/options', 'config/options/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/config/benchmark', 'config/benchmark/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/msg_defs', 'msg_defs/*.yaml'),
        *share_files(f'share/{PACKAGE_NAME}/launch', 'launch/*.launch.yaml'),
    ],
    python_requires='>=3.11',
    # Unpinned on purpose: the tested pins live in requirements.txt.
    install_requires=[
        'numpy',
        'scipy',
        'PyYAML',
        'rosbags',
        'mcap',
        'mcap-ros2-support',
        'matplotlib',
        # auv-nacfb sweep: the cluster, results.parquet, the progress bar (docs/sweeps.md)
        'dask',
        'distributed',
        'pyarrow',
        'tqdm',
    ],
    # `colcon test` runs pytest only for a package that declares it here (as ament_python
    # packages do); package.xml's test_depend says the same for rosdep.
    extras_require={
        'test': [
            'pytest',
            'pytest-timeout',
            'pytest-rerunfailures',
            'catkin-pkg',
        ],
    },
    zip_safe=True,
    maintainer='auv_nacfb developers',
    maintainer_email='auv_nacfb@example.com',
    description=(
        '3D path following of an underactuated AUV with neuro-adaptive command filtered '
        'backstepping (NACFB), over ROS 2'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'auv-nacfb = auv_nacfb.cli:main',
            *ROS_EXECUTABLES,
        ],
    },
)
