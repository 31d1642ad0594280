"""An add-on of one's own, outside the hdd-servo-ros repository's packages.

The one line that makes it part of the loop is its entry point in the group
``hdd_servo.compensators``: after ``pip install -e examples/hdd_example_addon`` (or a colcon
build of this folder) every node, script and study of the project finds it by name.
"""

from setuptools import find_packages, setup

package_name = 'hdd_example_addon'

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
    description='A model-based bias and friction compensator as an hdd-servo-ros add-on.',
    license='Apache-2.0',
    entry_points={
        'hdd_servo.compensators': [
            'peng-model = hdd_example_addon.peng_model:PENG_MODEL',
        ],
    },
)
