from glob import glob

from setuptools import find_packages, setup

package_name = 'hdd_nn'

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
        'Adaptive Gaussian RBF neural-network add-on compensator with forgetting factor, '
        'and its ROS 2 node.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'nn_node = hdd_nn.nn_node:main',
        ],
        # The registry's parts (hdd_common.registry): this package's are plug-ins like any other.
        'hdd_servo.compensators': [
            'rbf = hdd_nn.parts:RBF',
            'leaky-integrator = hdd_nn.parts:LEAKY_INTEGRATOR',
            'dob = hdd_nn.parts:DOB',
        ],
    },
)
