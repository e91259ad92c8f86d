"""Peak memory of `idol` commands: `python tests/memprobe.py CASES.json` imports the CLI once,
then runs each case (a list of arguments) in a forked child and prints one JSON line per case:
MEM {"argv", "rc", "stderr", "peak_mb"}; peak_mb is the child's maximum resident set (getrusage via wait4),
which includes the interpreter, torch and everything the case touched."""
from __future__ import annotations

import json
import os
import sys
import tempfile


def main() -> int:
    cases = json.loads(open(sys.argv[1]).read())
    from idol_core.cli import main as idol  # the imports every case shares (torch, ...)

    jobs = int(os.environ.get("MEMPROBE_JOBS", "2"))  # children at a time (each one's peak is its own)
    running: dict[int, tuple[int, list, object]] = {}
    results: dict[int, dict] = {}
    todo = list(enumerate(cases))
    while todo or running:
        while todo and len(running) < jobs:
            i, argv = todo.pop(0)
            err = tempfile.TemporaryFile("w+")
            pid = os.fork()
            if pid == 0:  # child: run the case with its stderr in the file, stdout discarded
                os.dup2(err.fileno(), 2)
                os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
                sys.stdout = os.fdopen(1, "w", closefd=False)
                sys.stderr = os.fdopen(2, "w", closefd=False)
                try:
                    code = idol(argv)
                except SystemExit as e:
                    code = e.code if isinstance(e.code, int) else 1
                sys.stderr.flush()
                os._exit(code)
            running[pid] = (i, argv, err)
        pid, status, usage = os.wait4(-1, 0)
        i, argv, err = running.pop(pid)
        err.seek(0)
        results[i] = {"argv": argv, "rc": os.waitstatus_to_exitcode(status), "stderr": err.read(),
                      "peak_mb": usage.ru_maxrss / 1024}
        err.close()
    for i in sorted(results):
        print("MEM " + json.dumps(results[i]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
