"""The workspace builds with colcon, as on a ROS 2 install, and installs what it declares.

colcon (from the venv) builds every package under src/ into a temporary directory;
the venv stands in for /opt/ros/jazzy. Then every console script declared in a
package's setup.py must exist as install/<pkg>/lib/<pkg>/<exe> (where ``ros2 run``
looks), ament_index_python must find every package, and share/dr_adaptation/config
must hold the repository's config/*.yaml.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)


def package_dirs() -> dict[str, Path]:
    """Return the packages under src/ by name (every folder with a package.xml)."""
    packages = {}
    for manifest in sorted(ROOT.glob('src/*/package.xml')):
        name = ET.parse(manifest).getroot().findtext('name')
        assert name, f'{manifest} names no package'
        packages[name] = manifest.parent
    return packages


def declared_console_scripts(setup_py: Path) -> list[str]:
    """Return the executable names of the ``console_scripts`` a setup.py declares.

    Reads the module-level ``CONSOLE_SCRIPTS`` list, or a literal
    ``entry_points={'console_scripts': [...]}`` argument, without running setup.py.
    """
    tree = ast.parse(setup_py.read_text(), str(setup_py))
    specs: list[str] | None = None
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == 'CONSOLE_SCRIPTS' for t in node.targets
        ):
            specs = ast.literal_eval(node.value)
        elif isinstance(node, ast.keyword) and node.arg == 'entry_points':
            if isinstance(node.value, ast.Dict):
                for key, value in zip(node.value.keys, node.value.values, strict=True):
                    if (
                        isinstance(key, ast.Constant)
                        and key.value == 'console_scripts'
                        and not isinstance(value, ast.Name)
                    ):
                        specs = ast.literal_eval(value)
    assert specs is not None, f'{setup_py}: no console_scripts found'
    return [spec.split('=', 1)[0].strip() for spec in specs]


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    colcon = VENV / 'bin' / 'colcon'
    assert colcon.exists(), f'{colcon} missing: run bash scripts/setup.sh'
    base = tmp_path_factory.mktemp('colcon')
    env = dict(os.environ)
    env.update(
        AMENT_PREFIX_PATH=str(VENV),
        CMAKE_PREFIX_PATH=str(VENV),
        PATH=f'{VENV / "bin"}{os.pathsep}{env["PATH"]}',
    )
    command = [
        str(colcon),
        '--log-base', str(base / 'log'),
        'build',
        '--base-paths', 'src',
        '--build-base', str(base / 'build'),
        '--install-base', str(base / 'install'),
        '--event-handlers', 'console_cohesion+',
        '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF',
    ]  # fmt: skip
    result = subprocess.run(
        command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, f'colcon build failed:\n{output[-6000:]}'
    return base / 'install'


def test_every_package_is_built(colcon_install: Path) -> None:
    for name in package_dirs():
        assert (colcon_install / name).is_dir(), name


def test_declared_console_scripts_are_installed(colcon_install: Path) -> None:
    checked = 0
    for name, directory in package_dirs().items():
        setup_py = directory / 'setup.py'
        if not setup_py.exists():
            continue  # ament_cmake package
        for exe in declared_console_scripts(setup_py):
            path = colcon_install / name / 'lib' / name / exe
            assert path.is_file() and os.access(path, os.X_OK), f'{path} missing'
            checked += 1
    assert checked > 0


def test_ament_index_finds_every_package(colcon_install: Path) -> None:
    names = list(package_dirs())
    prefixes = [str(colcon_install / name) for name in names] + [str(VENV)]
    env = dict(os.environ, AMENT_PREFIX_PATH=os.pathsep.join(prefixes))
    code = (
        'import sys\n'
        'from ament_index_python.packages import get_package_prefix\n'
        'for name in sys.argv[1:]:\n'
        '    print(name, get_package_prefix(name))\n'
    )
    result = subprocess.run(
        [sys.executable, '-c', code, *names], env=env, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    found = dict(line.split(' ', 1) for line in result.stdout.splitlines())
    for name in names:
        assert found[name] == str(colcon_install / name), name


def test_config_files_are_installed(colcon_install: Path) -> None:
    configs = sorted(p.name for p in (ROOT / 'config').glob('*.yaml'))
    if not configs:
        pytest.skip('config/ has no yaml files yet')
    share = colcon_install / 'dr_adaptation' / 'share' / 'dr_adaptation' / 'config'
    installed = sorted(p.name for p in share.glob('*.yaml'))
    assert installed == configs


def test_dr_interfaces_installs_dr_common_with_its_fast_dds_profile(colcon_install: Path) -> None:
    """Install dr_common (src/dr_interfaces/python) with dr_interfaces, importable there.

    Every file of the source lands in dr_interfaces' Python directory, and the package
    imports from there (ahead of the venv's editable path), profile file included.
    """
    version = f'python{sys.version_info.major}.{sys.version_info.minor}'
    site = colcon_install / 'dr_interfaces' / 'lib' / version / 'site-packages'
    source = ROOT / 'src' / 'dr_interfaces' / 'python' / 'dr_common'
    for path in sorted(source.rglob('*')):
        if path.is_file() and '__pycache__' not in path.parts:
            relative = path.relative_to(source.parent)
            assert (site / relative).is_file(), f'{relative} not installed'
    code = ('import dr_common.topics, dr_common.ros.node_runtime as r\n'
            'print(dr_common.topics.__file__); print(r.DDS_PROFILES.is_file())\n')
    # PYTHONPATH comes before the venv's site-packages and its dr_common.pth entry.
    env = dict(os.environ, PYTHONPATH=str(site))
    result = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    where, profile = result.stdout.split()
    assert Path(where).is_relative_to(site) and profile == 'True'
