"""Build script of the ament_python package dr_plant_sim."""

from setuptools import find_packages, setup

package_name = 'dr_plant_sim'

# The package's executables: the one list of them (test/test_workspace_colcon.py reads it).
CONSOLE_SCRIPTS = [
    'plant_sim = dr_plant_sim.plant_sim_node:main',
    'bag_player = dr_plant_sim.bag_player_node:main',
    'hardware_bridge = dr_plant_sim.hardware_bridge_node:main',
    'rig_loop = dr_plant_sim.rig_loop:main',
    'dr-rig-emulator = dr_plant_sim.rig_emulator:main',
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
    description='Sampled-data plant simulator of the adaptive delayed resonator and its node.',
    license='Apache-2.0',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
