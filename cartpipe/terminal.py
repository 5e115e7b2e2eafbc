"""The result document as the terminal shows it (``cartpipe run`` and ``repr`` of ``cartpipe.run``'s result)."""

from __future__ import annotations


def format_results(document) -> str:
    """The result document as a short table for a terminal."""
    rows = [(name, _format_value(r["value"]), r["unit"]) for name, r in document["results"].items()]
    width = max([len(r[0]) for r in rows] + [6])
    lines = [f"{document['pipeline']['name']}  (cartpipe {document['cartpipe_version']}, "
             f"{document['seconds_total']:.2f} s, peak {document['peak_memory_mb']:.0f} MB)"]
    for name, info in document["inputs"].items():
        lines.append(f"  input {name}: {info['path']}")
    lines.append("")
    lines += [f"  {name:<{width}}  {value:>14}  {unit}" for name, value, unit in rows] or ["  (no results)"]
    # Per-part tables (volume of surfaces in several pairs of parts): one line per pair.
    for step in document["steps"]:
        table = step["report"].get("parts")
        if isinstance(table, list):
            lines.append(f"  per pair of parts ({step['kernel']}):")
            lines += ["    " + ", ".join(f"{k} {_format_value(v) if isinstance(v, float) else v}"
                                         for k, v in row.items()) for row in table]
    for warning in document["warnings"]:
        lines.append(f"  warning: {warning}")
    return "\n".join(lines)


def _format_value(value):
    if value is None:
        return "n/a"
    return f"{value:.6g}" if abs(value) < 1e6 else f"{value:.6e}"
