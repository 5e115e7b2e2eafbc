"""Which of cartpipe's dependencies have binary wheels on PyPI for each platform and CPython.

For every platform (Linux x86_64 and aarch64, macOS arm64, Windows x86_64) and CPython
3.10-3.14 this asks pip to resolve every requirement of pyproject.toml (dependencies and
extras) from wheels only, exactly as a user's ``pip install`` on that machine would:

    pip --isolated install --dry-run --report R --no-deps --ignore-installed --only-binary :all:
        --platform TAG ... --python-version 3.X --target T REQUIREMENT ...

That is the resolution ``pip download --only-binary :all: --platform ... --python-version ...
--no-deps`` does, but only the wheels' metadata is fetched (PyPI serves it separately, PEP
658); ``--download`` runs ``pip download`` itself and fetches every wheel (gigabytes).
``--isolated`` keeps this machine's pip configuration (local mirrors, caps) out of it. A
requirement without a wheel is reported and dropped, and the rest resolved again.

Run by hand (it needs the network, about a minute)::

    python benchmarks/check_wheels.py            # markdown table on stdout
    python benchmarks/check_wheels.py --glibc 2.35
    python benchmarks/check_wheels.py --json benchmarks/results/wheels.json > benchmarks/results/wheels.md
    python benchmarks/check_wheels.py --from-json benchmarks/results/wheels.json   # table again, offline

Linux wheels are taken for glibc <= ``--glibc`` (default 2.28: RHEL/Rocky 8, Debian 10+,
Ubuntu 18.10+, most clusters); macOS for 14 (Sonoma) and older.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHONS = ("3.10", "3.11", "3.12", "3.13", "3.14")
_MISSING = re.compile(r"No matching distribution found for ([A-Za-z0-9_.\-]+)")


def platforms(glibc: str) -> dict:
    """Platform label -> the platform tags pip may take wheels of there."""
    major, minor = map(int, glibc.split("."))

    def linux(arch):
        tags = [f"manylinux_{major}_{m}_{arch}" for m in range(minor, 16, -1)]
        return tags + [f"manylinux2014_{arch}"] + ([f"manylinux2010_{arch}", f"manylinux1_{arch}"]
                                                    if arch == "x86_64" else [])

    return {
        "Linux x86_64": linux("x86_64"),
        "Linux aarch64": linux("aarch64"),
        "macOS arm64": ["macosx_14_0_arm64"],  # pip adds older macOS versions and universal2
        "Windows x86_64": ["win_amd64"],
    }


def requirements() -> dict:
    """Requirement (without its environment marker) -> (group, marker), from pyproject.toml.

    The group is ``runtime`` or the extra's name. Markers are shown, not evaluated: pip
    evaluates them for the running interpreter, not for ``--platform``/``--python-version``.
    """
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = [("runtime", project["dependencies"])] + list(project.get("optional-dependencies", {}).items())
    found = {}
    for group, reqs in groups:
        for req in reqs:
            requirement, _, marker = (part.strip() for part in req.partition(";"))
            if not requirement.startswith("cartpipe"):
                found.setdefault(requirement, (group, marker))
    return found


def name_of(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def resolve(requirements_, tags, python, download=False) -> dict:
    """Package name -> (version, wheel file name), or None where no wheel fits."""
    left = list(requirements_)
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        while left:
            report = Path(tmp) / "report.json"
            if download:
                command = [sys.executable, "-m", "pip", "--isolated", "download", "--quiet", "--dest", tmp]
            else:
                command = [sys.executable, "-m", "pip", "--isolated", "install", "--dry-run", "--quiet",
                           "--ignore-installed", "--report", str(report), "--target", str(Path(tmp) / "t")]
            command += ["--no-deps", "--only-binary", ":all:", "--python-version", python,
                        "--implementation", "cp", *[a for tag in tags for a in ("--platform", tag)], *left]
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode == 0:
                break
            missing = _MISSING.search(done.stderr)
            if missing is None:
                raise RuntimeError(f"pip failed for Python {python} {tags[0]}:\n{done.stderr}")
            name = name_of(missing.group(1))
            result[name] = None
            left = [r for r in left if name_of(r) != name]
        if download:
            for wheel in Path(tmp).glob("*.whl"):
                name, version = wheel.name.split("-")[:2]
                result[name.lower().replace("_", "-")] = (version, wheel.name)
        elif left:
            for item in json.loads(report.read_text())["install"]:
                wheel = item["download_info"]["url"].rsplit("/", 1)[-1]
                result[item["metadata"]["name"].lower().replace("_", "-")] = (item["metadata"]["version"], wheel)
    return result


def version_span(pythons) -> str:
    """``["3.10", "3.11", "3.12"]`` -> ``"3.10-3.12"``; gaps listed."""
    if not pythons:
        return "**none**"
    if list(pythons) == list(PYTHONS[PYTHONS.index(pythons[0]):PYTHONS.index(pythons[0]) + len(pythons)]):
        return pythons[0] if len(pythons) == 1 else f"{pythons[0]}-{pythons[-1]}"
    return ", ".join(pythons)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--glibc", default="2.28", help="newest glibc of the Linux targets (default 2.28)")
    parser.add_argument("--download", action="store_true", help="pip download every wheel instead of metadata")
    parser.add_argument("--json", metavar="FILE", help="also write the raw findings as JSON")
    parser.add_argument("--from-json", metavar="FILE",
                        help="print the table from the findings a previous run wrote with --json (no network)")
    args = parser.parse_args(argv)
    reqs = requirements()
    targets = platforms(args.glibc)
    jobs = [(label, python) for label in targets for python in PYTHONS]
    if args.from_json:
        previous = json.loads(Path(args.from_json).read_text())
        found = {(label, python): {name: (tuple(by_label[label][python]) if by_label[label][python] else None)
                                   for name, by_label in previous.items()}
                 for label, python in jobs}
    else:
        with ThreadPoolExecutor(max_workers=4) as pool:
            found = dict(zip(jobs, pool.map(lambda job: resolve(reqs, targets[job[0]], job[1], args.download), jobs)))
    # One row a package: the first group naming it (runtime before the extras).
    names = {}
    for requirement in reqs:
        names.setdefault(name_of(requirement), requirement)
    print(f"Binary wheels on PyPI (CPython {PYTHONS[0]}-{PYTHONS[-1]}; Linux glibc <= {args.glibc}, "
          f"macOS 14 arm64, Windows x86_64): the CPython versions each requirement installs on.\n")
    print("| requirement | group | installed where | " + " | ".join(targets) + " |")
    print("|---|---|---|" + "---|" * len(targets))
    raw = {}
    for name, requirement in names.items():
        cells = []
        for label in targets:
            have = [python for python in PYTHONS if found[(label, python)].get(name)]
            versions = sorted({found[(label, python)][name][0] for python in have})
            cells.append(version_span(have) + (f" ({', '.join(versions)})" if versions else ""))
            raw.setdefault(name, {})[label] = {python: found[(label, python)].get(name) for python in PYTHONS}
        group, marker = reqs[requirement]
        print(f"| `{requirement}` | {group} | {f'`{marker}`' if marker else 'everywhere'} | " + " | ".join(cells) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps(raw, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
