from setuptools import find_packages, setup

package_name = 'hdd_ros'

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
        "rclpy glue of the HDD servo graph's nodes: QoS, takes with the publisher's GID, "
        'the input waiter, parameter declaration and the node lifecycle.'
    ),
    license='Apache-2.0',
)
