"""Helpers of the hostile-input battery (tests/test_hostile_*.py): run the real CLI in a
subprocess and judge the outcome the way issue 19 does. A case is clean when it exits non-zero
with exactly one line on stderr that says what is wrong (no traceback), or succeeds with a
complete result; and in both cases leaves no debris."""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT / "examples" / "photos" / "pose2sim_cam01_frame000.jpg"
BVH = ROOT / "examples" / "motion" / "cmu_01_01.bvh"


def env(**extra: str) -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    e.pop("IDOL_DEBUG", None)
    e.pop("IDOL_TEST_KILL_AT", None)
    e.update(extra)
    return e


def idol(*args, timeout: float = 300, extra_env: dict | None = None, module: str = "idol_core.cli",
         preexec_fn=None) -> subprocess.CompletedProcess:
    """`python -m idol_core.cli ARGS` (stdin closed, stderr not a terminal)."""
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout, env=env(**(extra_env or {})), stdin=subprocess.DEVNULL,
                          preexec_fn=preexec_fn)


def forkrun(cases: list, workdir: Path, timeout: float = 900) -> list[dict]:
    """tests/forkrun.py: each case (argv list or {"argv", "env", "fsize"}) in a forked child of one
    interpreter; -> one dict per case (argv, rc, stdout, stderr, peak_mb, seconds), in order."""
    import json

    cases_file = Path(workdir) / "forkrun_cases.json"
    cases_file.write_text(json.dumps([c if isinstance(c, dict) else [str(a) for a in c] for c in cases]))
    r = subprocess.run([sys.executable, str(ROOT / "tests" / "forkrun.py"), str(cases_file)], capture_output=True,
                       text=True, cwd=ROOT, env=env(), timeout=timeout, stdin=subprocess.DEVNULL)
    cases_file.unlink()
    assert r.returncode == 0, r.stderr[-3000:]
    out = [json.loads(ln[4:]) for ln in r.stdout.splitlines() if ln.startswith("RUN ")]
    assert len(out) == len(cases), r.stdout[-2000:] + r.stderr[-2000:]
    return out


def completed(res: dict) -> subprocess.CompletedProcess:
    return subprocess.CompletedProcess(res["argv"], res["rc"], res["stdout"], res["stderr"])


def error_lines(r: subprocess.CompletedProcess) -> list[str]:
    return [ln for ln in r.stderr.splitlines() if ln.strip()]


def assert_one_line_error(r: subprocess.CompletedProcess, *words: str) -> str:
    """Non-zero exit, exactly one stderr line, no traceback, and the line names `words`."""
    lines = error_lines(r)
    assert r.returncode not in (0, None) and r.returncode > 0, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    assert len(lines) == 1, r.stderr[-3000:]
    line = lines[0]
    assert "error" in line, line
    for w in words:
        assert w.lower() in line.lower(), (w, line)
    return line


def snapshot(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under folder ({} if it does not exist)."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def debris(parent: Path, keep: set[str] = frozenset()) -> list[str]:
    """Hidden staging / set-aside / temp entries left in parent (and its subfolders' parents)."""
    if not parent.exists():
        return []
    return sorted(p.name for p in parent.iterdir()
                  if p.name not in keep and p.name.startswith(".") and (".idol-" in p.name or p.name.count(".") >= 2))


def run_main_here(main, args, argv0: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """main(argv) of a CLI in this process (no interpreter start-up: for the many argument
    cases); stdout / stderr captured, SystemExit (argparse) turned into the return code."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
    return subprocess.CompletedProcess([*argv0, *map(str, args)], code, out.getvalue(), err.getvalue())


def idol_here(*args) -> subprocess.CompletedProcess:
    """`idol ARGS` in this process (run_main_here)."""
    from idol_core.cli import main

    return run_main_here(main, args, ("idol",))


def npy_header(descr: str, shape: tuple) -> bytes:
    import io

    import numpy as np

    b = io.BytesIO()
    np.lib.format.write_array_header_1_0(b, {"descr": descr, "fortran_order": False, "shape": shape})
    return b.getvalue()


def zip_bomb(path: Path, members: dict[str, tuple[str, tuple]]) -> Path:
    """A valid .npz whose members (name -> (dtype descr, shape)) are zero arrays of that declared
    size, deflated ~1000:1 in well under a second (one 16 MB block of zeros compressed once and
    repeated; the CRCs are right, so numpy's own loader would inflate it all)."""
    import struct
    import zlib

    chunk = bytes(1 << 24)
    fresh = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = fresh.compress(chunk) + fresh.flush(zlib.Z_FULL_FLUSH)
    body, central = bytearray(), bytearray()
    for name, (descr, shape) in members.items():
        head = npy_header(descr, shape)
        import numpy as np

        n = int(np.prod(shape)) * np.dtype(descr).itemsize
        c = zlib.compressobj(9, zlib.DEFLATED, -15)
        data = bytearray(c.compress(head) + c.flush(zlib.Z_FULL_FLUSH))
        crc = zlib.crc32(head)
        full, rest = divmod(n, len(chunk))
        for _ in range(full):
            data += block
            crc = zlib.crc32(chunk, crc)
        data += c.compress(chunk[:rest]) + c.flush()
        crc = zlib.crc32(chunk[:rest], crc) & 0xFFFFFFFF
        fname = (name + ".npy").encode()
        usize = len(head) + n
        assert usize < 2 ** 32 and len(data) < 2 ** 32
        offset = len(body)
        body += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0x21, crc, len(data), usize, len(fname), 0)
        body += fname + data
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0x21, crc, len(data), usize,
                               len(fname), 0, 0, 0, 0, 0, offset) + fname
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), len(body), 0)
    path.write_bytes(bytes(body + central + end))
    return path
