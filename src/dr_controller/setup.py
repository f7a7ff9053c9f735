"""Build script of the ament_python package dr_controller."""

from setuptools import find_packages, setup

package_name = 'dr_controller'

# The package's executables: the one list of them (test/test_workspace_colcon.py reads it).
CONSOLE_SCRIPTS = [
    'dr_controller = dr_controller.controller_node:main',
]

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
    maintainer='adaptive-dr maintainers',
    maintainer_email='maintainers@adaptive-dr.invalid',
    description='Delayed-resonator feedback law and its node.',
    license='Apache-2.0',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
