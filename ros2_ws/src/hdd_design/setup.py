from setuptools import find_packages, setup

package_name = 'hdd_design'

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
        'Design tools beyond the paper: Theorem 1 certificate, stability and performance '
        'maps of the NN add-on (no nodes).'
    ),
    license='Apache-2.0',
)
