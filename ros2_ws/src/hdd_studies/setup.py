from setuptools import find_packages, setup

package_name = 'hdd_studies'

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
        'The paper studies of the HDD servo workspace: Section 5 (in-process and '
        'through the graph), Section 6 (the spin stand) and the analysis of recorded bags.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'analyze_bags = hdd_studies.analysis:main',
        ],
    },
)
