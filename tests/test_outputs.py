"""Safe outputs and the CLI's error boundary: inputs never overwritten, nothing half-written
left behind on errors, full or read-only disks, and signals."""

import errno
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.dataset import write_grid
from gridnav.data.validate import validate
from gridnav.errors import describe
from gridnav.outputs import Interrupted, atomic_outputs, deferred_signals, handle_signals, publish
from scenes import write_scene

ROOT = Path(__file__).resolve().parents[1]


def run(*args, **kwargs):
    return CliRunner().invoke(main, [str(a) for a in args], **kwargs)


def partials(folder) -> list[str]:
    return sorted(p.name for p in Path(folder).rglob(".*partial-*"))


def dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


# ---------------------------------------------------------------- an output is never an input

@pytest.mark.parametrize("command", [
    ["preview", "{f}", "-o", "{f}"],
    ["export", "--format", "zhu2017", "{f}", "-o", "{f}"],
    ["import-zhu", "{f}", "-o", "{f}"],
    ["merge", "{f}", "-o", "{f}"],
    ["preview", "{f}", "-o", "{dir}/./sub/../{name}"],  # another spelling of the same file
])
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(grid_file, tmp_path, command):
    (tmp_path / "sub").mkdir()
    before = grid_file.read_bytes()
    args = [a.format(f=grid_file, dir=grid_file.parent, name=grid_file.name) for a in command]
    result = run(*args)
    assert result.exit_code == 1, result.output
    assert "would destroy the input" in result.output and result.output.count("\n") == 1
    assert grid_file.read_bytes() == before and partials(tmp_path) == []


def test_a_link_to_the_input_is_refused(grid_file, tmp_path):
    link = tmp_path / "link.h5"
    link.symlink_to(grid_file)
    assert run("export", "--format", "zhu2017", grid_file, "-o", link).exit_code == 1
    assert validate(grid_file) == []


def test_render_scene_refuses_to_write_over_its_scene(tmp_path):
    scene = write_scene(tmp_path)
    before = scene.read_text()
    result = run("render-scene", scene, "-o", scene)
    assert result.exit_code == 1 and "would destroy the input" in result.output
    assert scene.read_text() == before


# ---------------------------------------------------------------- temporaries

def test_a_failed_commit_leaves_no_temporary_and_the_old_target(tmp_path, monkeypatch):
    target = tmp_path / "out.h5"
    target.write_bytes(b"old")

    def full(tmp, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    monkeypatch.setattr("gridnav.dataset.publish", full)
    with pytest.raises(OSError):
        write_grid(target, make_grid())
    assert target.read_bytes() == b"old" and partials(tmp_path) == []


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path):
    target = tmp_path / "out.h5"
    stale = tmp_path / f".out.h5.partial-{dead_pid()}"
    alive = tmp_path / f".out.h5.partial-{os.getppid()}"  # a running process: may still be writing
    other = tmp_path / f".other.h5.partial-{dead_pid()}"
    for path in (stale, alive, other):
        path.write_bytes(b"x" * 100)
    write_grid(target, make_grid())
    assert not stale.exists() and alive.exists() and other.exists()
    assert validate(target) == []


def test_files_that_belong_together_are_published_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "r.json", tmp_path / "r.md"
    with pytest.raises(RuntimeError):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_text("{}")
            raise RuntimeError("the second could not be written")
    assert not a.exists() and not b.exists() and partials(tmp_path) == []
    with atomic_outputs([a, b]) as (ta, tb):
        ta.write_text("{}")
        tb.write_text("# r")
    assert a.read_text() == "{}" and b.read_text() == "# r"


def test_a_signal_during_the_final_flush_is_held_then_interrupts_without_publishing(tmp_path):
    tmp, target = tmp_path / ".t.partial-1", tmp_path / "t"
    tmp.write_text("done")
    steps = []
    with handle_signals():
        with pytest.raises(Interrupted):
            with deferred_signals():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                steps.append("flushed")  # not cut short: the signal is held until the block ends
                publish(tmp, target)
    assert steps == ["flushed"] and not target.exists() and not tmp.exists()


def test_no_publish_after_a_signal_a_library_swallowed(tmp_path):
    tmp, target = tmp_path / ".t.partial-1", tmp_path / "t"
    tmp.write_text("half")
    with handle_signals():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
        except Interrupted:
            pass  # what an h5py weakref callback does to an exception
        with pytest.raises(Interrupted):
            publish(tmp, target)
    assert not target.exists() and not tmp.exists()


# ---------------------------------------------------------------- the error boundary

def test_an_unforeseen_error_is_one_line_and_debug_shows_the_traceback(grid_file, monkeypatch):
    def broken(path):
        raise ValueError("something deep inside a library\nsecond line")

    monkeypatch.setattr("gridnav.summary.summary", broken)
    result = run("info", grid_file)
    assert result.exit_code == 1
    assert result.output.startswith("Error: unexpected builtins.ValueError: something deep inside a library")
    assert result.output.count("\n") == 1 and "--debug" in result.output
    result = run("--debug", "info", grid_file)
    assert isinstance(result.exception, ValueError)
    monkeypatch.setenv("GRIDNAV_DEBUG", "1")
    assert isinstance(run("info", grid_file).exception, ValueError)


@pytest.mark.parametrize("error, expected", [
    (OSError(errno.ENOSPC, "No space left on device", "/d/.out.h5.partial-12"), "/d/out.h5: no space left"),
    (OSError(errno.EROFS, "Read-only file system", "/d/x.png"), "/d/x.png: read-only file system"),
    (OSError(errno.EACCES, "Permission denied", "/d/x.png"), "/d/x.png: permission denied"),
    (OSError("Can't write data (file write failed: filename = '/d/.g.h5.partial-3', errno = 28, error "
             "message = 'No space left on device')"), "/d/g.h5: no space left"),
    (OSError("Unable to open file (unable to lock file, errno = 11)"), "locked by another process"),
    (MemoryError(), "out of memory"),
])
def test_describe_names_the_file_and_the_fix(error, expected):
    assert expected in describe(error)


# ---------------------------------------------------------------- full and read-only disks

@pytest.fixture
def tiny_disk(tmp_path):
    """Mount a 2 MiB tmpfs (skipped where this user cannot mount); yields a function remounting it."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or not shutil.which("mount") or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")

    def remount(options):
        subprocess.run(["mount", "-o", f"remount,{options}", str(mount)], check=True)

    yield mount, remount
    subprocess.run(["umount", str(mount)], check=True)


def _gridnav(*args, bypass_space_check=False, timeout=120):
    """The gridnav script in a subprocess (a full disk breaks HDF5 for the rest of a process)."""
    code = "from gridnav.cli import console; console()"
    if bypass_space_check:  # let HDF5 itself run into the full disk
        code = "import gridnav.outputs as o, gridnav.dataset as d; d.check_free_space = lambda *a, **k: None; " + code
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_leaves_nothing(tiny_disk, tmp_path):
    mount, _ = tiny_disk
    source, dump = tmp_path / "big.h5", tmp_path / "dump.h5"
    write_grid(source, make_grid(np.ones((10, 10), bool), views=2, size=48))  # 2.7 MiB of noise per view
    assert run("export", "--format", "zhu2017", source, "-o", dump).exit_code == 0
    for bypass in (False, True):  # refused up front; and HDF5 meeting ENOSPC itself
        out = _gridnav("import-zhu", dump, "-o", mount / "z.h5", bypass_space_check=bypass)
        assert out.returncode == 1, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1, out.stderr  # one line, no traceback, no crash
        assert ("no space left" if bypass else "is free on the file system") in out.stderr
        assert os.listdir(mount) == []
    export = _gridnav("export", "--format", "zhu2017", source, "-o", mount / "e.h5")
    assert export.returncode == 1 and "no space left" in export.stderr and os.listdir(mount) == []


# A command whose write meets the full disk while its frames still name the file's datasets:
# after HDF5 fails to close the file, freeing those datasets (the traceback's frames) crashes
# HDF5 (SIGSEGV), which the command's own exit must never reach.
_DATASETS_IN_FRAMES = """
import click, gc, h5py, numpy as np, os, sys
leave = os._exit
os._exit = lambda code: (gc.collect(), leave(code))  # a collection on the way out frees any cycle
from gridnav.cli import console, main
from gridnav.outputs import atomic_output

@main.command()
@click.argument("out")
def fill(out):
    with atomic_output(out) as tmp, h5py.File(tmp, "w") as f:
        views = f.create_dataset("v", shape=(600, 48, 48, 3), dtype=np.uint8, chunks=(1, 48, 48, 3),
                                 compression="gzip", compression_opts=1)
        views[:] = np.random.default_rng(0).integers(0, 255, views.shape, dtype=np.uint8)
        paths = f.create_dataset("p", shape=(1000, 1000), dtype=np.int16, chunks=(100, 1000), compression="gzip")
        paths[:] = 1

sys.argv[1:] = ["fill", sys.argv[1]]
console()
"""


@pytest.mark.slow
def test_a_failed_write_exits_without_freeing_the_broken_files_objects(tiny_disk):
    mount, _ = tiny_disk
    out = subprocess.run([sys.executable, "-c", _DATASETS_IN_FRAMES, str(mount / "f.h5")], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 1, (out.returncode, out.stderr)
    assert "no space left" in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert os.listdir(mount) == []


def test_a_read_only_folder_is_refused_before_any_work(tiny_disk, grid_file):
    mount, remount = tiny_disk
    remount("ro")
    for args in (["preview", grid_file, "-o", mount / "p.png"], ["train", "--data", grid_file, "--out", mount / "r"],
                 ["export", "--format", "zhu2017", grid_file, "-o", mount / "e.h5"], ["data", "-o", mount / "d"]):
        result = run(*args)
        assert result.exit_code == 1, result.output
        assert "read-only file system" in result.output and result.output.count("\n") == 1


# ---------------------------------------------------------------- signals and worker processes

def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        pytest.skip("/proc/PID/task/PID/children is not available here")


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
def test_killing_render_scene_with_workers_leaves_no_process_and_no_output(tmp_path, signum):
    scene = ROOT / "scenes" / "kitchen.xml"
    out = tmp_path / "k.h5"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    process = subprocess.Popen([sys.executable, "-m", "gridnav", "render-scene", scene, "-o", out, "--workers", "2",
                                "--size", "128x128", "--samples", "12", "--no-progress"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 60
    while not (partials(tmp_path) and len(_children(process.pid)) >= 3) and time.time() < deadline:
        time.sleep(0.2)  # rendering has begun: the two workers and the resource tracker run
    workers = _children(process.pid)
    assert len(workers) >= 3, workers
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == (143 if signum == signal.SIGTERM else -signal.SIGKILL), stderr
    deadline = time.time() + 10
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers)
    assert not out.exists()
    if signum == signal.SIGTERM:
        assert partials(tmp_path) == [] and "interrupted by SIGTERM" in stderr
    else:  # nothing can clean up after SIGKILL: the next writer of the same output does
        assert partials(tmp_path)
        write_grid(out, make_grid())
        assert partials(tmp_path) == []


@pytest.mark.slow
def test_an_interrupted_training_says_one_line_and_nothing_about_leaked_semaphores(tmp_path):
    """Ctrl-C on a training: exit 130 and the one-line error only. The script leaves through
    os._exit once h5py is loaded (a failed command, see gridnav.cli.console), which skipped
    multiprocessing's clean-up, and its resource tracker then warned of leaked semaphores."""
    data = tmp_path / "grid.h5"
    write_grid(data, make_grid(np.ones((3, 3), bool), views=1, size=36))
    process = subprocess.Popen([sys.executable, "-m", "gridnav", "train", "--data", str(data), "--out",
                                str(tmp_path / "run"), "--steps", "1000000", "--image-size", "36", "--workers", "2",
                                "--log-every", "200", "--pretrain-samples", "0", "--no-progress"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout.readline().startswith("step ")  # the workers are running and reporting
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["Error: interrupted by SIGINT; temporaries removed, no output was left "
                                           "half-written"], stderr
