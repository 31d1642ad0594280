from glob import glob

from setuptools import find_packages, setup

package_name = 'hdd_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='hdd-servo-ros developers',
    maintainer_email='dev@hdd-servo-ros.invalid',
    description=(
        'In-process servo-loop simulation, reproduction study, process orchestration and '
        'bag tools of the HDD servo workspace.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = hdd_sim.recorder_node:main',
            'replay_bag = hdd_sim.replay:main',
            'analyze_bags = hdd_sim.analysis:main',
            'servo_bag = hdd_sim.bag:bag_main',
        ],
    },
)
