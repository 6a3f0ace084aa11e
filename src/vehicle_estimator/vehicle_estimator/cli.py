"""Command line entry point."""


def main() -> int:
    raise SystemExit('vehicle-estimator: not implemented yet')
