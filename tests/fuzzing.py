"""The fuzz driver: `gflow check`, and a short `gflow run` of what checks, on hostile files and on
seeded mutations of diagrams, all in this one process, each case under a time limit.

    python tests/fuzzing.py --memory-mb 1536 [--mutants N --seed S --workdir DIR] FILE...

prints one JSON line per case: its name, the command, the exit status, stdout and stderr (cut),
and `crash`: the traceback of an exception that escaped `gflow` (a MemoryError under the
memory limit, a hang past the time limit) or None. tests/test_fuzz.py runs it in a subprocess
and asserts on the lines; the memory limit (RLIMIT_AS) is set here, before anything is read.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import re
import resource
import shutil
import signal
import sys
import traceback

CASE_TIMEOUT_S = 60        # a case still running after this is a hang
SHORT_RUN_STOP_S = "0.02"  # the run after a clean check: a few hundred steps
RUN_LIMITS = {"MAX_STEPS": 50_000, "MAX_LOG_VALUES": 1_000_000, "MAX_STATES": 100_000}  # keep runs short
VALID_SEED_SHARE = 0.7    # of the mutants, this share comes from the seeds that check clean
OUTPUT_CHARS = 4000        # stdout and stderr as reported (their full length is reported too)

TOKENS = [b".nan", b".inf", b"-.inf", b"1e400", b"1.0e-320", b"9" * 400, b"*a", b"&a ", b"[", b"]", b"{", b"}",
          b": ", b"- ", b"\t", b"\x00", b"\xe9", b"\xff\xfe", b"!!python/object/apply:os.system ['true']",
          b"!!binary ", b"<<: ", b"---\n", b"\n", b"'", b'"', b"#", b"|\n", b"->", b", ", b"0x1F", b"017",
          b"true", b"null", b"~", b"subsystem", b"/dev/zero", b"1000000000", b"-1", b"0", b"1e-12", b"1e12",
          b"\r\n", b"\xc0\xaf", b"&b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]", b"[[[[[[[[[[[[[[[[", b"x" * 300]
NUMBER_RE = re.compile(rb"(?<![A-Za-z_])[-+]?[0-9]+(\.[0-9]*)?([eE][-+]?[0-9]+)?")
EXTREMES = [b"0", b"-0.0", b"1.0e-320", b"1e308", b"-1e308", b".nan", b".inf", b"1e-300", b"123456789012", b"-1"]


class Hang(BaseException):
    """A case past CASE_TIMEOUT_S (BaseException: nothing in gflow may swallow it)."""


def _alarm(signum, frame):
    raise Hang(f"still running after {CASE_TIMEOUT_S} s")


def mutate(data: bytes, rng: random.Random) -> bytes:
    """data with one to three random edits: bytes, tokens, lines, numbers."""
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(8)
        n = len(data)
        at = rng.randint(0, n)
        if op == 0 and n:
            data = data[:at - 1] + bytes([rng.randrange(256)]) + data[at:]
        elif op == 1:
            data = data[:at] + rng.choice(TOKENS) + data[at:]
        elif op == 2:
            data = data[:at] + data[at + rng.randint(1, 20):]
        elif op in (3, 4, 5):
            lines = data.split(b"\n")
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            if op == 3:
                lines.insert(i, lines[j])
            elif op == 4:
                del lines[i]
            else:
                lines[i], lines[j] = lines[j], lines[i]
            data = b"\n".join(lines)
        elif op == 6:
            found = list(NUMBER_RE.finditer(data))
            if found:
                m = rng.choice(found)
                data = data[:m.start()] + rng.choice(EXTREMES) + data[m.end():]
        else:
            data = data[:at]
    return data


def run_case(name: str, argv: list[str]) -> dict:
    from gflow.cli import main
    out, err = io.StringIO(), io.StringIO()
    crash = None
    status = None
    signal.setitimer(signal.ITIMER_REAL, CASE_TIMEOUT_S)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main(argv)
    except BaseException:  # noqa: BLE001 - what escapes gflow is the finding
        crash = traceback.format_exc(limit=-8)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    o, e = out.getvalue(), err.getvalue()
    return {"case": name, "cmd": argv[0], "status": status, "crash": crash, "stdout": o[:OUTPUT_CHARS],
            "stderr": e[:OUTPUT_CHARS], "stdout_chars": len(o), "stderr_chars": len(e)}


def check_then_run(name: str, path: str, emit) -> None:
    first = run_case(name, ["check", path])
    emit(first)
    if first["status"] == 0 and first["crash"] is None:
        emit(run_case(name, ["run", path, "--quiet", "--stop", SHORT_RUN_STOP_S]))


def _workdirs(root: str, files: list[str]) -> dict[str, str]:
    """A folder per seed folder, with its parts/ linked, so that mutants include what their seeds include."""
    dirs = {}
    for f in files:
        src = os.path.dirname(os.path.abspath(f))
        if src not in dirs:
            d = os.path.join(root, f"seeds{len(dirs)}")
            os.makedirs(d, exist_ok=True)
            if os.path.isdir(os.path.join(src, "parts")):
                os.symlink(os.path.join(src, "parts"), os.path.join(d, "parts"))
            dirs[src] = d
    return dirs


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    ap.add_argument("--memory-mb", type=int, required=True)
    ap.add_argument("--mutants", type=int, default=0, help="mutants in all (the files are then their seeds)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", help="where mutants are written (needed with --mutants)")
    ap.add_argument("--keep", help="a folder to keep the mutants that crash or hang in, to replay them")
    a = ap.parse_args()
    limit = a.memory_mb * 2**20
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
    signal.signal(signal.SIGALRM, _alarm)
    import gflow.budget
    from gflow.library import load_library
    load_library()

    def emit(result):
        print(json.dumps(result), flush=True)

    if not a.mutants:
        for f in a.files:
            check_then_run(os.path.basename(f), f, emit)
        return 0
    for k, v in RUN_LIMITS.items():
        setattr(gflow.budget, k, v)
    rng = random.Random(a.seed)
    dirs = _workdirs(a.workdir, a.files)
    seeds = [(f, open(f, "rb").read()) for f in a.files]
    valid = [s for s in seeds if run_case(s[0], ["check", s[0]])["status"] == 0]
    for i in range(a.mutants):  # mostly mutants of valid diagrams: a small edit then often still runs
        f, data = rng.choice(valid if valid and rng.random() < VALID_SEED_SHARE else seeds)
        path = os.path.join(dirs[os.path.dirname(os.path.abspath(f))], f"m{i}_{os.path.basename(f)}")
        with open(path, "wb") as out:
            out.write(mutate(data, rng))
        name = f"mutant {i} of {os.path.basename(f)} (seed {a.seed})"
        crashed = []
        check_then_run(name, path, lambda r: (emit(r), r["crash"] and crashed.append(r)))
        if crashed and a.keep:
            os.makedirs(a.keep, exist_ok=True)
            shutil.copy(path, os.path.join(a.keep, os.path.basename(path)))
        os.remove(path)
    shutil.rmtree(a.workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
