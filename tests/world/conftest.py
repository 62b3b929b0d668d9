"""Helpers of the world-model tests (the scenarios and their maps are fixtures of tests/conftest.py)."""

from __future__ import annotations


def to_toml(doc: dict, prefix: str = "") -> str:
    """A tiny TOML writer for test documents (scalars, arrays of scalars, tables, arrays of tables)."""

    def scalar(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        return repr(v)

    lines: list[str] = []
    subs: list[str] = []
    for k, v in doc.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            subs.append(f"\n[{key}]\n" + to_toml(v, key))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                subs.append(f"\n[[{key}]]\n" + to_toml(item, key))
        else:
            lines.append(f"{k} = {scalar(v)}")
    return "\n".join(lines) + "\n" + "".join(subs)
