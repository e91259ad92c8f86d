"""Issue 19, group 3: output folders are switched atomically and checked before the work.

The kill tests run the real `idol animate` in a subprocess over an older complete result and
SIGKILL it at each point of the commit window: the staging folder complete but not switched in
("staged"), the folders switched but the old one not yet removed ("swapped"), the old one half
removed ("cleaning"), and on the portable no-exchange path between its two renames ("aside");
plus once from outside while the frames are being written. Each time the output folder holds
exactly the old result or exactly the new one, and the next run removes what the killed one left."""
from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hostile import BVH, PHOTO, ROOT, assert_one_line_error, debris, env, idol, idol_here, snapshot
from idol_core.io import atomic

ANIM = ["--size", "32", "48", "--camera", "front"]


@pytest.fixture(scope="module")
def avatar_file(tmp_path_factory, free_body):
    from idol_core.avatar.avatar import save_avatar
    from idol_core.avatar.build import build_avatar
    from idol_core.body.sampling import sample_surface_by_uv

    s = sample_surface_by_uv(free_body, 3000, seed=0)
    path = tmp_path_factory.mktemp("avatar") / "avatar.npz"
    save_avatar(path, build_avatar(free_body, s, colors=s.uv[:, [0, 1, 0]], betas=np.zeros(free_body.num_betas)))
    return path


@pytest.fixture(scope="module")
def results(avatar_file, tmp_path_factory):
    """An old result (3 turntable frames) and the new one (4 frames), each made uninterrupted."""
    from idol_core.cli import main

    base = tmp_path_factory.mktemp("results")
    assert main(["animate", str(avatar_file), "-o", str(base / "old"), "--max-frames", "3", *ANIM]) == 0
    assert main(["animate", str(avatar_file), "-o", str(base / "new"), "--max-frames", "4", *ANIM]) == 0
    old, new = snapshot(base / "old"), snapshot(base / "new")
    assert len(old) == 4 and len(new) == 5 and old != new  # frames + animation.mp4
    return base, old, new


def _copy(src: Path, dst: Path) -> None:
    import shutil

    shutil.copytree(src, dst)


KILLS = [("staged", False, "old"), ("swapped", False, "new"), ("cleaning", False, "new"),
         ("aside", True, "old"), ("swapped", True, "new")]


@pytest.fixture(scope="module")
def runs(avatar_file, results, tmp_path_factory):
    """The runs of this file that must be processes of their own, each a forked child of one
    interpreter (tests/forkrun.py: the imports paid once, two at a time): each kill point of the
    commit window (SIGKILL from inside, at the point), a full disk, and reconstruct killed after
    the switch. -> {name: (folder, CompletedProcess)}."""
    from hostile import completed, forkrun
    from idol_core.pipeline.reconstruct import OUTPUT_NAMES

    base = results[0]
    jobs = {}
    for point, no_exchange, _ in KILLS:
        d = tmp_path_factory.mktemp(f"kill_{point}")
        _copy(base / "old", d / "out")
        extra = {"IDOL_TEST_KILL_AT": point} | ({"IDOL_ATOMIC_NO_EXCHANGE": "1"} if no_exchange else {})
        jobs[(point, no_exchange)] = (d, {"argv": _argv("animate", avatar_file, "-o", d / "out", "--max-frames", "4",
                                                        *ANIM), "env": extra})
    d = tmp_path_factory.mktemp("full_disk")
    _copy(base / "old", d / "out")
    # RLIMIT_FSIZE makes every write past 20 kB fail (EFBIG, as a full disk fails with ENOSPC)
    jobs["full_disk"] = (d, {"argv": _argv("animate", avatar_file, "-o", d / "out", "--max-frames", "4", "--ply",
                                           *ANIM), "fsize": 20_000})
    d = tmp_path_factory.mktemp("reconstruct")
    (d / "avatar").mkdir()
    for name in sorted(OUTPUT_NAMES - {"animation", "scene.blend"}):
        (d / "avatar" / name).write_bytes(b"old " + name.encode())
    jobs["reconstruct"] = (d, {"argv": _argv("reconstruct", PHOTO, "-o", d / "avatar", "--model", "baseline",
                                             "--num-gaussians", "1000", "--no-clothing"),
                               "env": {"IDOL_TEST_KILL_AT": "cleaning"}})
    done = forkrun([case for _, case in jobs.values()], tmp_path_factory.mktemp("forkrun"))
    return {key: (d, completed(res)) for (key, (d, _)), res in zip(jobs.items(), done)}


def _argv(*args) -> list[str]:
    return [str(a) for a in args]


@pytest.mark.parametrize("point, no_exchange, expect", KILLS)
def test_killed_in_the_commit_window_leaves_old_or_new(point, no_exchange, expect, avatar_file, results, runs):
    _, old, new = results
    tmp, r = runs[(point, no_exchange)]
    out = tmp / "out"
    assert r.returncode == -signal.SIGKILL, (r.returncode, r.stderr[-2000:])
    if point == "aside":  # portable path, killed between its renames: the old result is set aside ...
        assert not out.exists() and len(debris(tmp)) == 2  # (and the new one is still staged)
        atomic.clean_stale(out)  # ... and the next run (any command on this folder) puts it back
    assert snapshot(out) == {"old": old, "new": new}[expect]
    # the next run removes what the killed one left and writes a complete result
    r = idol_here("animate", avatar_file, "-o", out, "--max-frames", "4", *ANIM)
    assert r.returncode == 0, r.stderr
    assert snapshot(out) == new and debris(tmp) == []


def test_killed_from_outside_while_writing(avatar_file, results, tmp_path):
    base, old, _ = results
    out = tmp_path / "out"
    _copy(base / "old", out)
    cmd = [sys.executable, "-m", "idol_core.cli", "animate", str(avatar_file), "-o", str(out), "--motion", str(BVH),
           "--fps", "30", "--max-frames", "400", *ANIM]
    p = subprocess.Popen(cmd, cwd=ROOT, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            stages = [d for d in tmp_path.iterdir() if atomic.STAGE_TAG in d.name]
            if stages and len(list(stages[0].glob("frame_*.png"))) >= 3:
                break
            time.sleep(0.02)
        assert p.poll() is None, "the run ended before it could be killed while writing"
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
    assert snapshot(out) == old  # the frames written so far are in the staging folder only
    assert len(debris(tmp_path)) == 1
    atomic.check_output_dir(out, lambda n: True)  # any later run cleans the dead process' staging
    assert debris(tmp_path) == [] and snapshot(out) == old


def test_output_checked_before_the_work(avatar_file, tmp_path):
    """Each is one line, before the avatar is even read (a missing avatar would be a later error)."""
    missing = tmp_path / "no_avatar.npz"
    (tmp_path / "file").write_text("x")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("my notes")
    cases = {tmp_path / "file": "not a folder", tmp_path / "file" / "sub": "under",
             tmp_path / "mine": "not an earlier result"}
    for i, (out, words) in enumerate(cases.items()):
        r = (idol if i == 0 else idol_here)("animate", missing, "-o", out, *ANIM)  # one through a real process
        assert_one_line_error(r, words)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "my notes"  # a user's folder is never replaced
    assert debris(tmp_path) == []


def _read_only_run(ro: Path, *args) -> subprocess.CompletedProcess:
    """`idol ARGS` with `ro` not writable: chmod 555 for a normal user; as root (who writes
    anywhere) a read-only bind mount in a private mount namespace."""
    os.chmod(ro, 0o555)
    cmd = [sys.executable, "-m", "idol_core.cli", *map(str, args)]
    if os.geteuid() == 0:
        import shutil

        if shutil.which("unshare") is None:
            pytest.skip("running as root without unshare(1): no way to make a read-only folder")
        script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'
        probe = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script, str(ro), "true"],
                               capture_output=True)
        if probe.returncode != 0:
            pytest.skip(f"running as root without mount namespaces: {probe.stderr.decode().strip()[:80]}")
        cmd = ["unshare", "-m", "--propagation", "private", "sh", "-c", script, str(ro), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env(), timeout=120)


def test_read_only_folder_is_one_line_before_the_work(tmp_path):
    """The avatar does not even exist: the output check comes first."""
    ro = tmp_path / "ro"
    ro.mkdir()
    try:
        r = _read_only_run(ro, "animate", tmp_path / "avatar.npz", "-o", ro / "out", *ANIM)
        assert_one_line_error(r, "cannot write")
        assert list(ro.iterdir()) == []
    finally:
        os.chmod(ro, 0o755)


def test_full_disk_keeps_the_old_result(results, runs):
    """A real write failure in a subprocess while the frames are written (see `runs`)."""
    _, old, _ = results
    tmp, r = runs["full_disk"]
    assert_one_line_error(r, "file")
    assert snapshot(tmp / "out") == old and debris(tmp) == []


def test_no_space_left_message_and_old_result(monkeypatch, tmp_path):
    """ENOSPC inside the commit block: one line naming the full disk, the old result untouched."""
    from idol_core.errors import error_line

    out = tmp_path / "out"
    out.mkdir()
    (out / "frame_00000.png").write_bytes(b"old")
    with pytest.raises(OSError) as e:
        with atomic.atomic_dir(out, lambda n: n.startswith("frame_")) as stage:
            (stage / "frame_00000.png").write_bytes(b"new")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(stage / "frame_00001.png"))
    line, code = error_line(e.value)
    assert "disk full" in line and code == 1 and "\n" not in line
    assert (out / "frame_00000.png").read_bytes() == b"old" and debris(tmp_path) == []


def test_free_space_is_checked_first(tmp_path, monkeypatch):
    import shutil

    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(atomic.shutil, "disk_usage", lambda p: usage._replace(free=10 << 20))
    with pytest.raises(atomic.OutputDirError, match="MB free"):
        atomic.check_output_dir(tmp_path / "out", lambda n: True, need_bytes=50 << 20)
    atomic.check_output_dir(tmp_path / "out", lambda n: True, need_bytes=5 << 20)
    assert list(tmp_path.iterdir()) == []  # the probe leaves nothing


def test_new_folder_permissions_and_exchange(tmp_path):
    out = tmp_path / "a" / "b"
    with atomic.atomic_dir(out, lambda n: True) as stage:
        (stage / "x").write_text("1")
    mode = os.stat(out).st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o777 & ~umask  # not mkdtemp's 0700
    with atomic.atomic_dir(out, lambda n: True) as stage:
        (stage / "y").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["y"] and debris(out.parent) == []


def test_output_folder_fsyncs_its_files_and_folders(tmp_path, monkeypatch):
    """atomic_dir (always durable): every staged file and the staging folder before the rename,
    the parent after it; a second write over the first does the same for its own files."""
    synced, real = [], os.fsync
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd))[1])
    out = tmp_path / "ckpt" / "step_000001"
    with atomic.atomic_dir(out, lambda n: True) as stage:
        (stage / "a.bin").write_bytes(b"1")
        (stage / "b.json").write_text("{}")
    names = [Path(p).name for p in synced]
    assert sorted(names[:2]) == ["a.bin", "b.json"] and names[2].startswith(".step_000001")
    assert synced[3] == str(out.parent) and len(synced) == 4
    synced.clear()
    with atomic.atomic_dir(out, lambda n: True) as stage:
        (stage / "c.bin").write_bytes(b"2")
    assert Path(synced[0]).name == "c.bin" and str(out.parent) in synced
    assert sorted(p.name for p in out.iterdir()) == ["c.bin"] and debris(out.parent) == []


def test_reconstruct_killed_after_the_switch_holds_the_new_result(runs):
    """`idol reconstruct` over an older result (stand-in files of the same names), killed while
    the old folder is half removed: DIR holds exactly the new, complete result."""
    from idol_core.avatar.avatar import load_avatar
    from idol_core.pipeline.reconstruct import OUTPUT_NAMES

    tmp, r = runs["reconstruct"]
    out = tmp / "avatar"
    old_files = sorted(OUTPUT_NAMES - {"animation", "scene.blend"})
    assert r.returncode == -signal.SIGKILL, (r.returncode, r.stderr[-2000:])
    assert sorted(p.name for p in out.iterdir()) == old_files
    assert not any((out / n).read_bytes().startswith(b"old ") for n in old_files)  # all new, none old
    assert load_avatar(out / "avatar.npz").num_gaussians == 1000
    assert len(debris(tmp)) == 1  # the half-removed old folder, until the next run
    atomic.clean_stale(out)
    assert debris(tmp) == []


def test_writes_are_fsynced_around_the_rename(tmp_path, monkeypatch):
    """Power loss keeps the old result or the new one: a file is fsynced before its rename and its
    folder after; an output folder's files and folders are fsynced before the swap, the parent
    after it (what os.fsync was called on, read back from /proc/self/fd)."""
    synced: list[str] = []
    real = os.fsync

    def record(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", record)
    atomic.write_text_atomic(tmp_path / "a.txt", "x")
    assert len(synced) == 2 and Path(synced[0]).name.startswith(".a.txt.") and synced[1] == str(tmp_path)
    assert (tmp_path / "a.txt").read_text() == "x"
    for old in (False, True):  # a new folder, then a swap over the previous result
        synced.clear()
        with atomic.atomic_dir(tmp_path / "out", lambda n: True) as stage:
            (stage / "sub").mkdir()
            (stage / "sub" / "f.bin").write_bytes(b"1")
            (stage / "g.bin").write_bytes(b"2")
        staged = [p for p in synced if atomic.STAGE_TAG in p]
        assert {Path(p).name for p in staged} >= {"f.bin", "g.bin", "sub"}, synced
        assert any(Path(p).name.startswith(".out" + atomic.STAGE_TAG) for p in staged)  # the stage folder
        last_staged = max(i for i, p in enumerate(synced) if atomic.STAGE_TAG in p and Path(p).name in ("f.bin", "g.bin"))
        assert str(tmp_path) in synced[last_staged + 1:], (old, synced)  # the parent, after the new files
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["g.bin", "sub"] and debris(tmp_path) == []
