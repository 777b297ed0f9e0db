from setuptools import find_packages, setup

package_name = 'ucika_optimiser'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='UC-Ika sim maintainers',
    maintainer_email='ucika-sim@example.com',
    description='Design optimiser for the UC-Ika 1 fish robot.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'optimiser = ucika_optimiser.ros.optimiser_node:main',
            # The bag tool lives in ucika_sim (beside the bag code); it stays registered here so that
            # `ros2 run ucika_optimiser ucika-bag` and its install path do not change.
            'ucika-bag = ucika_sim.cli.bag:main',
            'ucika-replay = ucika_optimiser.ros.replay:main',
            'ucika-main = ucika_optimiser.main_job:main',
        ],
    },
)
