"""ament_python package sioc_ros: the estimator node, the demo publisher, the sioc CLI."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'sioc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    package_data={'sioc_core': ['py.typed'], 'sioc_ros': ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.xml')),
    ],
    python_requires='>=3.10',
    install_requires=['setuptools', 'numpy', 'scipy', 'PyYAML', 'matplotlib', 'rosbags',
                      'tqdm'],
    extras_require={
        # python-control: the reference the tests hold sioc_core.lqr and the estimator to
        'test': ['pytest', 'hypothesis', 'control'],
        # URDF models (sioc_core.robots): Pinocchio for the dynamics, Crocoddyl and the
        # example-robot-data URDFs to make optimal data. pin < 4.1: crocoddyl 3.2.1's
        # wheels are built against libpinocchio 4.0 and, beside 4.1, compute wrong
        # dynamics or crash (no pip conflict is reported). example-robot-data-loaders 5.0
        # pins example-robot-data 5.0 (6.0 cannot be installed beside crocoddyl 3.2).
        'robots': ['pin>=4.0,<4.1', 'crocoddyl>=3.2.1,<3.3',
                   'example-robot-data-loaders>=5.0,<6'],
        # sioc fleet (sioc_ros.fleet): many recordings on dask.distributed, the results
        # table as Parquet, Dask's dashboard (bokeh). dask and distributed release
        # together (same version).
        'fleet': ['dask>=2024.1', 'distributed>=2024.1', 'pyarrow>=14', 'bokeh>=3.1'],
    },
    zip_safe=True,
    maintainer='sioc developers',
    maintainer_email='sioc@example.com',
    description='Online inverse optimal control (SIOC) for ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sioc = sioc_ros.cli.main:console',
            'estimator = sioc_ros.nodes.estimator:main',
            'lifecycle_estimator = sioc_ros.nodes.lifecycle_estimator:main',
            'demo_lqr = sioc_ros.nodes.demo_lqr:main',
            'robot_planner = sioc_ros.nodes.robot_planner:main',
        ],
    },
)
