"""Run several `lastwb` command lines in one interpreter: `python -m tests.badinput.drive JSON`.

bin/lastwb is `sys.exit(LastWorkbench.cli.main.main())`; this calls the same main(argv)
for each command line and prints, as JSON, each one's exit status, stdout, stderr and
time.  The corpus is ~30 files x 4 commands, and interpreter start-up (numpy, scipy) is
most of each refusal's time, so one start per file instead of per run keeps the test
fast; test_badinput.py also runs a few cases through bin/lastwb itself.  Warnings are
shown every time (not once per place), as each separate process would show them.
"""
import contextlib
import io
import json
import sys
import time
import traceback
import warnings


def main():
    runs = json.loads(sys.argv[1])
    from LastWorkbench.cli.main import main as lastwb
    results = []
    for argv in runs:
        err, out = io.StringIO(), io.StringIO()
        t0 = time.monotonic()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), \
                warnings.catch_warnings():
            warnings.simplefilter("always")
            try:
                rc = lastwb(argv)
            except SystemExit as exc:        # argparse
                rc = exc.code if isinstance(exc.code, int) else 1
            except BaseException:            # what the real process would end with
                traceback.print_exc()
                rc = 1
        results.append({"rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue(),
                        "took": time.monotonic() - t0})
    sys.stdout.write(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
