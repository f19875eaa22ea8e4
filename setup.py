"""Setuptools script for the quadrnn_ros ament_python package."""

from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE_NAME = 'quadrnn_ros'

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE_NAME + '/config', glob('config/*.yaml')),
    ],
    # The RNN observer's compiled kernel: optional, so a machine without a C compiler still
    # installs the package and the observer runs its numpy implementation instead.
    # The plant's compiled physics tick, optional likewise (the Python physics runs instead);
    # no fused multiply-adds, so its RK4 is the Python integrator's arithmetic to the bit.
    ext_modules=[Extension(PACKAGE_NAME + '.control._rnn_kernel',
                           ['quadrnn_ros/control/_rnn_kernel.c'], optional=True),
                 Extension(PACKAGE_NAME + '.plant._plant_kernel',
                           ['quadrnn_ros/plant/_plant_kernel.c'], optional=True,
                           extra_compile_args=['-ffp-contract=off'])],
    install_requires=['setuptools'],
    # colcon picks its pytest step (instead of unittest) from these; see README "colcon test".
    tests_require=['pytest'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='quadrnn dev',
    maintainer_email='dev@quadrnn.invalid',
    description=(
        'Adaptive backstepping controller with an RNN uncertainty observer '
        'for a DJI Matrice 100 quadrotor (ROS 2 Jazzy).'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = quadrnn_ros.nodes:controller_main',
            'sim = quadrnn_ros.nodes:sim_main',
            'trajectory = quadrnn_ros.nodes:trajectory_main',
            'bridge = quadrnn_ros.nodes:bridge_main',
            'sil = quadrnn_ros.tools.sil:main',
            'evaluate = quadrnn_ros.tools.evaluate:main',
            'campaign = quadrnn_ros.tools.campaign:main',
            'bench = quadrnn_ros.tools.bench:main',
            'robustness = quadrnn_ros.tools.robustness:main',
            'preflight = quadrnn_ros.tools.preflight:main',
            'identify = quadrnn_ros.tools.identify:main',
        ],
    },
)
