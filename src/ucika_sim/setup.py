from glob import glob

from setuptools import find_packages, setup

package_name = 'ucika_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/meshes', sorted(glob('meshes/*.stl'))),
        ('share/' + package_name + '/foxglove', sorted(glob('foxglove/*.json'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='UC-Ika sim maintainers',
    maintainer_email='ucika-sim@example.com',
    description='Simulation of the UC-Ika 1 fish robot.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = ucika_sim.ros.simulator_node:main',
            'tail_driver = ucika_sim.ros.tail_driver_node:main',
            'recorder = ucika_sim.ros.recorder_node:main',
            'ucika-record = ucika_sim.ros.recorder_node:record_main',
            'foxglove_bridge = ucika_sim.ros.foxglove_bridge_node:main',
            'ucika-evaluate = ucika_sim.cli.evaluate:main',
            'ucika-figures = ucika_sim.cli.figures:main',
            'ucika-urdf = ucika_sim.cli.urdf:main',
        ],
    },
)
