"""Command line entry point (filled in by the simulator work)."""


def main() -> int:
    raise SystemExit('source-sim: not implemented yet')
