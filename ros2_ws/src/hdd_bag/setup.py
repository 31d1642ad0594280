from setuptools import find_packages, setup

package_name = 'hdd_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='hdd-servo-ros developers',
    maintainer_email='dev@hdd-servo-ros.invalid',
    description=(
        'Recording, bag format and replay of the HDD servo graph: the recorder node, '
        'rosbag2-compatible MCAP bags, bag info/recover and replay.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = hdd_bag.recorder_node:main',
            'replay_bag = hdd_bag.replay:main',
            'servo_bag = hdd_bag.bag:bag_main',
        ],
    },
)
