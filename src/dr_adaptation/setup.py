"""Build script of the ament_python package dr_adaptation."""

import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'dr_adaptation'
here = os.path.dirname(os.path.abspath(__file__))

# The package's executables: the one list of them (test/test_workspace_colcon.py reads it).
CONSOLE_SCRIPTS = [
    'adaptation_supervisor = dr_adaptation.supervisor_node:main',
    'dr-simulate = dr_adaptation.cli.simulate:main',
    'dr-design = dr_adaptation.cli.design:main',
    'recorder = dr_adaptation.recorder_node:main',
    'dr-replay = dr_adaptation.cli.replay:main',
    'dr-report = dr_adaptation.cli.report:main',
    'dr-export = dr_adaptation.cli.export:main',
    'dr-experiment = dr_adaptation.cli.experiment:main',
    'dr-study = dr_adaptation.cli.study:main',
    'dr-identify = dr_adaptation.cli.identify:main',
]

# The repository's config/*.yaml; config/ is at the repository root, two levels up. The
# paths are relative to this directory, the working directory of pip and colcon builds.
config_files = sorted(glob(os.path.join('..', '..', 'config', '*.yaml'), root_dir=here))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', config_files),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='adaptive-dr maintainers',
    maintainer_email='maintainers@adaptive-dr.invalid',
    description='Adaptation of the delayed resonator: tuning, spectrum, correction, supervisor.',
    license='Apache-2.0',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
