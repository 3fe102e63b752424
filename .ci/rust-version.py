#!/usr/bin/env python3
"""The declared toolchain is the real one: the workspace's `rust-version` must be at least
the highest `rust-version` among the locked dependencies, as `cargo metadata` reports them.
Exits 1 naming the dependency that needs more."""
import json
import subprocess
import sys


def version(text):
    parts = [int(p) for p in text.split(".")]
    return tuple(parts + [0] * (3 - len(parts)))


meta = json.loads(
    subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--locked"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
)
members = set(meta["workspace_members"])
ours = {p["rust_version"] for p in meta["packages"] if p["id"] in members}
if len(ours) != 1 or None in ours:
    sys.exit(f"workspace members declare rust-version {sorted(map(str, ours))}: expected one value")
declared = ours.pop()
needed = max(
    ((version(p["rust_version"]), p["name"], p["version"]) for p in meta["packages"]
     if p["id"] not in members and p.get("rust_version")),
    default=((0, 0, 0), "", ""),
)
if version(declared) < needed[0]:
    sys.exit(
        f"rust-version {declared} in Cargo.toml is below {'.'.join(map(str, needed[0]))}, "
        f"which {needed[1]} {needed[2]} declares"
    )
print(f"rust-version {declared} covers every locked dependency (highest: {needed[1]} {needed[2]}, "
      f"{'.'.join(map(str, needed[0]))})")
