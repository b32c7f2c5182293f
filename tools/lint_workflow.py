"""Run `snakemake --lint` and fail on every lint except the missing conda/container one.

Conda and containers are not reachable on the project's machines; the environment is the
pinned virtual environment made by tools/setup.sh instead.
"""

from __future__ import annotations

import re
import subprocess
import sys

IGNORED = ("Specify a conda environment or container for each rule.",)


def main() -> int:
    proc = subprocess.run(["snakemake", "--lint"], capture_output=True, text=True, check=False)
    text = proc.stdout + proc.stderr
    lints = re.findall(r"^\s+\* (.+?):\s*$", text, flags=re.MULTILINE)
    kept = [lint for lint in lints if lint not in IGNORED]
    if "Traceback" in text or "Error" in text.split("Lints for")[0]:
        print(text)
        print("lint: snakemake could not parse the workflow", file=sys.stderr)
        return 1
    if proc.returncode != 0 and not lints:
        print(text)
        return proc.returncode
    for lint in kept:
        print(f"lint: {lint}")
    print(
        f"lint: {len(lints)} lints, {len(lints) - len(kept)} ignored (conda/container), "
        f"{len(kept)} to fix"
    )
    if kept:
        print(text)
    return 1 if kept else 0


if __name__ == "__main__":
    sys.exit(main())
