"""`lastwb`: the pipeline from the command line (runs without the FreeCAD GUI).

Problems with the input end in one line on stderr, `lastwb: error: WHERE: WHAT`, and
exit status 2; no output file is left behind (every file is written to a temporary
name and renamed when complete).
"""
import argparse
import sys
import time

from LastWorkbench.core.errors import LastWBError

EXIT_BAD_INPUT = 2


class Progress:
    """A one-line progress bar on stderr (quiet when stderr is not a terminal)."""

    def __init__(self, label, stream=sys.stderr):
        self.label, self.stream = label, stream
        self.tty = stream.isatty()
        self.last = 0.0

    def __call__(self, done, total, message=""):
        now = time.monotonic()
        if not self.tty or (done < total and now - self.last < 0.1):
            return
        self.last = now
        width = 30
        fill = int(width * done / max(total, 1))
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total} {message[:40]:40s}")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


# Each subcommand module has register(subparsers); add new stages here, in pipeline order.
SUBCOMMANDS = ["LastWorkbench.cli.scan", "LastWorkbench.cli.calibrate", "LastWorkbench.cli.fit",
               "LastWorkbench.cli.segment", "LastWorkbench.cli.measure", "LastWorkbench.cli.lastdb",
               "LastWorkbench.cli.customize", "LastWorkbench.cli.toolpath", "LastWorkbench.cli.batch"]


def build_parser():
    import importlib
    p = argparse.ArgumentParser(prog="lastwb", description="Foot scan to custom shoe last.")
    sub = p.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(name).register(sub)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except LastWBError as exc:
        print(f"lastwb: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("lastwb: interrupted", file=sys.stderr)
        return 130
