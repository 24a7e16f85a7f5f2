"""The bundled scenes travel with the package: a wheel installed outside the source tree has them."""

import importlib.util
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_an_installed_wheel_carries_the_bundled_scenes_and_renders_them(tmp_path):
    if importlib.util.find_spec("setuptools") is None:
        pytest.skip("setuptools is not installed, so no wheel can be built offline")
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                            "-w", str(tmp_path / "wheel"), str(ROOT)], capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = (tmp_path / "wheel").glob("gridnav-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"gridnav/scenes/{p.relative_to(ROOT / 'scenes').as_posix()}" for p in (ROOT / "scenes").rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    assert shipped <= names, f"not in the wheel: {sorted(shipped - names)[:5]}"
    site = tmp_path / "site"
    installed = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site),
                                str(wheel)], capture_output=True, text=True)
    assert installed.returncode == 0, installed.stderr[-2000:]
    # from outside the source tree, with the wheel's gridnav first on the path
    code = (f"import sys; sys.path.insert(0, {str(site)!r})\n"
            "import gridnav.bundled as b; print(b.__file__); print(b.SCENES)\n"
            "sys.argv[1:] = ['data', '--scenes', 'tiny_bathroom', '--size', '16', '--samples', '1', '-o', 'out']\n"
            "from gridnav.cli import console; console()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={"MUJOCO_GL": "egl", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-2000:]
    module, scenes = out.stdout.splitlines()[:2]
    assert module.startswith(str(site)) and Path(scenes) == site / "gridnav" / "scenes"
    assert (tmp_path / "out" / "tiny_bathroom.h5").is_file()
