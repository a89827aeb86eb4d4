import os
from pathlib import Path

import pytest

from deepv2cd.utils.atomic import atomic_directory, atomic_path, atomic_write_text


def test_atomic_write_replaces_and_uses_normal_permissions(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write_text(target, "one")
    atomic_write_text(target, "two")
    assert target.read_text() == "two"
    mask = os.umask(0)
    os.umask(mask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~mask)
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_failed_write_leaves_the_old_file(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_atomic_directory_appears_only_when_complete(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with atomic_directory(out) as tmp:
            (tmp / "x").write_text("1")
            raise RuntimeError("failed")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_directory(out) as tmp:
        (tmp / "x").write_text("1")
    assert (out / "x").read_text() == "1"
    with pytest.raises(FileExistsError, match="not empty"):
        with atomic_directory(out):
            pass
    with atomic_directory(out, overwrite=True) as tmp:
        (tmp / "y").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["y"]


def _frames(folder, n, size=(64, 192)):
    import numpy as np
    from PIL import Image

    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        Image.fromarray(rng.integers(0, 256, (*size, 3)).astype(np.uint8)).save(folder / f"{i:03d}.png")
    (folder / "intrinsics.txt").write_text("110 110 95.5 31.5")
    return folder


def test_a_predict_killed_with_sigkill_leaves_nothing_after_the_next_run(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    frames = _frames(tmp_path / "frames", 24)
    runs = tmp_path / "runs"
    out = runs / "out"
    cmd = [sys.executable, "-m", "deepv2cd", "predict", "--input", str(frames), "--out", str(out), "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (runs.is_dir() and any(p.name.startswith(".out.") for p in runs.iterdir())):
        if proc.poll() is not None:
            pytest.fail("predict ended before it could be killed")
        time.sleep(0.05)
    time.sleep(0.5)  # inside the run, writing keyframes
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert any(p.name.startswith(".out.") for p in runs.iterdir())  # SIGKILL left its temporary folder
    subprocess.run(cmd + ["--max-frames", "5"], env=env, check=True, capture_output=True)
    assert sorted(p.name for p in runs.iterdir()) == ["out"]


def test_the_temporary_folder_of_a_running_process_is_kept(tmp_path):
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    script = ("import time, sys\nfrom deepv2cd.utils.atomic import atomic_directory\n"
              f"with atomic_directory({str(out)!r}) as tmp:\n    print(tmp, flush=True)\n    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        live = Path(proc.stdout.readline().strip())
        assert live.is_dir()
        with atomic_directory(out / ".." / "other") as tmp:  # another output: unrelated
            (tmp / "x").write_text("1")
        with atomic_directory(out, overwrite=True) as tmp:
            (tmp / "y").write_text("2")
        assert live.is_dir() and (out / "y").is_file()
    finally:
        proc.kill()
        proc.wait()
    time.sleep(0.1)
    with atomic_directory(out, overwrite=True) as tmp:  # now its owner is gone: removed
        (tmp / "z").write_text("3")
    assert not live.exists()
