"""Run many `idol` commands in forked children of ONE interpreter (the imports every case shares,
torch and the pipelines, paid once): `python tests/forkrun.py CASES.json` prints one line per
case, in order: RUN {"argv", "rc", "stdout", "stderr", "peak_mb", "seconds"}.

A case is a list of arguments, or {"argv": [...], "env": {name: value} (set in the child only),
"fsize": bytes (RLIMIT_FSIZE in the child, SIGXFSZ ignored: every write past it fails as on a
full disk)}. Each child is a real process of its own: its exit status (negative: killed by that
signal, e.g. -9 for the commit-window kills), its own stdout / stderr, and peak_mb, its maximum
resident set (getrusage via wait4: the interpreter, torch and everything the case touched). The
parent never runs torch itself (forking after that could hang the children's thread pools)."""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time


def _child(case: dict, out, err, idol) -> None:
    os.dup2(out.fileno(), 1)
    os.dup2(err.fileno(), 2)
    sys.stdout = os.fdopen(1, "w", closefd=False)
    sys.stderr = os.fdopen(2, "w", closefd=False)
    os.environ.update(case.get("env", {}))
    if case.get("fsize"):
        import resource
        import signal

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (case["fsize"], case["fsize"]))
    try:
        code = idol(case["argv"])
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def main() -> int:
    cases = [c if isinstance(c, dict) else {"argv": c} for c in json.loads(open(sys.argv[1]).read())]
    import idol_core.pipeline.animate  # noqa: F401  (the imports every case shares)
    import idol_core.pipeline.reconstruct  # noqa: F401
    from idol_core.cli import main as idol

    jobs = int(os.environ.get("FORKRUN_JOBS", "2"))  # children at a time (each one's peak is its own)
    running: dict[int, tuple[int, object, object, float]] = {}
    results: dict[int, dict] = {}
    todo = list(enumerate(cases))
    while todo or running:
        while todo and len(running) < jobs:
            i, case = todo.pop(0)
            out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
            pid = os.fork()
            if pid == 0:
                _child(case, out, err, idol)
            running[pid] = (i, out, err, time.perf_counter())
        pid, status, usage = os.wait4(-1, 0)
        i, out, err, t0 = running.pop(pid)
        out.seek(0)
        err.seek(0)
        results[i] = {"argv": cases[i]["argv"], "rc": os.waitstatus_to_exitcode(status), "stdout": out.read(),
                      "stderr": err.read(), "peak_mb": usage.ru_maxrss / 1024,
                      "seconds": round(time.perf_counter() - t0, 2)}
        out.close()
        err.close()
    for i in sorted(results):
        print("RUN " + json.dumps(results[i]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
