"""
The house: the README's layout agrees with the tree, and the layers keep their boundaries.

Layers and what each may import (first party and third party):

- ``core``: numpy, scipy, OpenCV; never rosbags, rclpy, matplotlib or the other layers;
- ``bags``: the core and rosbags (mcap for salvage); never rclpy, matplotlib, offline, ros;
- ``offline``: the core, bags, matplotlib, Pillow, tqdm, dask and fsspec (optional, imported
  where used); never rclpy or ros;
- ``ros``: the only layer that imports rclpy and the ROS interface packages.
"""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'radist_ros'
ROS_PACKAGES = {'rclpy', 'radist_msgs', 'sensor_msgs', 'geometry_msgs', 'nav_msgs', 'std_msgs',
                'std_srvs', 'diagnostic_msgs', 'rcl_interfaces', 'builtin_interfaces'}
FORBIDDEN = {
    'core': {'rosbags', 'mcap', 'matplotlib', 'PIL', 'tqdm', 'radist_ros.bags',
             'radist_ros.offline', 'radist_ros.ros', 'radist_ros.cli'} | ROS_PACKAGES,
    'bags': {'matplotlib', 'PIL', 'tqdm', 'radist_ros.offline', 'radist_ros.ros',
             'radist_ros.cli'} | ROS_PACKAGES,
    'offline': {'radist_ros.ros', 'radist_ros.cli'} | ROS_PACKAGES,
    'ros': {'radist_ros.offline', 'radist_ros.cli'},
}


def modules() -> list[str]:
    """Every module of the package as a dotted name relative to ``radist_ros``."""
    return sorted('.'.join(p.relative_to(PACKAGE).with_suffix('').parts)
                  for p in PACKAGE.rglob('*.py'))


def imports_of(path: Path) -> set[str]:
    """Absolute names of everything a module imports, wherever in the file (also lazily)."""
    package = '.'.join(('radist_ros',) + path.relative_to(PACKAGE).parent.parts)
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit('.', node.level - 1)[0] if node.level > 1 else package
                names.add(f'{base}.{node.module}' if node.module else base)
            else:
                names.add(node.module)
    return names


def violates(name: str, forbidden: set[str]) -> bool:
    return any(name == f or name.startswith(f + '.') for f in forbidden)


@pytest.mark.parametrize('layer', sorted(FORBIDDEN))
def test_layer_imports_stay_inside_its_boundary(layer):
    offending = {f'{p.relative_to(ROOT)}: {name}'
                 for p in (PACKAGE / layer).rglob('*.py') for name in imports_of(p)
                 if violates(name, FORBIDDEN[layer])}
    assert not offending, f'{layer} imports what its layer must not: {sorted(offending)}'


def test_only_the_ros_layer_imports_rclpy():
    users = {str(p.relative_to(ROOT)) for p in PACKAGE.rglob('*.py')
             if any(violates(n, {'rclpy'}) for n in imports_of(p))}
    assert users and all(u.startswith('radist_ros/ros/') for u in users), users


def test_importing_the_core_loads_no_adapter_library():
    """
    The import graph at run time, not only the source.

    The whole core is importable without rosbags, rclpy or matplotlib being loaded.
    """
    code = ('import sys, importlib, pkgutil, radist_ros.core as c\n'
            'for m in pkgutil.iter_modules(c.__path__):\n'
            '    importlib.import_module(f"{c.__name__}.{m.name}")\n'
            'print(" ".join(sorted(n for n in ("rosbags", "rclpy", "matplotlib") '
            'if n in sys.modules)))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ''


def readme_layout() -> tuple[set[str], set[str]]:
    """
    Return the packages and modules the README's layout block names.

    ``pkg/`` lines and the module names (``name`` without ``.py``) listed after them, until the
    next package line.
    """
    text = (ROOT / 'README.md').read_text()
    block = text.split('## Layout', 1)[1].split('```')[1]
    packages, names, current = set(), set(), None
    for line in block.splitlines():
        m = re.match(r'(radist_ros(?:/\w+)?)/\s', line + ' ')
        if m:
            current = m.group(1).replace('/', '.')
            packages.add(current)
            line = line[m.end():]
        elif not line.startswith(' '):
            current = None
        if current:
            for word in re.findall(r'\b([a-z_][a-z0-9_]*)\.py\b', line):
                names.add(f'{current}.{word}')
    return packages, names


def test_readme_layout_agrees_with_the_tree():
    packages, names = readme_layout()
    tree_packages = {'radist_ros'} | {'radist_ros.' + p.parent.relative_to(PACKAGE).as_posix()
                                      .replace('/', '.')
                                      for p in PACKAGE.rglob('__init__.py') if p.parent != PACKAGE}
    tree_modules = {f'radist_ros.{m}' for m in modules() if not m.endswith('__init__')}
    assert packages == tree_packages, (f'README layout packages: missing '
                                       f'{tree_packages - packages}, stale '
                                       f'{packages - tree_packages}')
    assert names == tree_modules, (f'README layout modules: missing '
                                   f'{sorted(tree_modules - names)}, stale '
                                   f'{sorted(names - tree_modules)}')
