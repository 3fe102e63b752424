"""A run directory and a sweep's results, read into pandas DataFrames.

The files are those `decswarm run` and `decswarm sweep` write (docs/user-guide.md, "What a
run writes"). Every column has one type; a cell a row kind does not have (a target's
control in `ticks.csv`, a metric of another mission in `metrics.csv`) is NaN.
"""

from __future__ import annotations

import csv
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["Run", "RunError", "read_run", "read_sweep"]


class RunError(ValueError):
    """A run or sweep directory that is not one, or not whole: the message names the file."""


# ticks.csv's two headers: UAV missions (UAV and target rows) and fusion (sensor rows).
UAV_HEADER = ["tick", "t", "agent", "x", "y", "v", "heading", "f", "phi", "goal_x", "goal_y", "neighbours"]
# A 3D formation's: the altitude, the climb rate and the goal's altitude beside the plane's.
UAV_HEADER_3D = [
    "tick", "t", "agent", "x", "y", "z", "v", "heading", "f", "phi", "climb", "goal_x", "goal_y", "goal_z", "neighbours",
]
SENSOR_HEADER = ["tick", "t", "agent", "truth_x", "truth_y", "est_x", "est_y", "p_xx", "p_yy"]
# metrics.csv's whole-number columns (nullable Int64: a fusion run has no UAVs to count;
# `tick` is int64); every other column is a float (NaN where empty).
METRIC_INTS = {"tick", "live_uavs", "deadline_misses", "safety_interventions"}
# Which optional frames each mission has.
MISSIONS = {"formation": set(), "tracking": {"tracking"}, "fusion": {"fusion"}}
# Cells of tracking.jsonl and fusion.jsonl that hold square matrices, row-major.
MATRICES = {"P", "P_prior", "R"}


@dataclass
class Run:
    """One run directory. `tracking` and `fusion` are None for a mission without them,
    `wind` for a run without `[world.wind]`."""

    path: Path
    summary: dict[str, Any]
    scenario: dict[str, Any]
    ticks: pd.DataFrame
    metrics: pd.DataFrame
    events: pd.DataFrame
    tracking: pd.DataFrame | None = None
    fusion: pd.DataFrame | None = None
    graph: dict[str, Any] | None = field(default=None)
    wind: pd.DataFrame | None = None

    @property
    def mission(self) -> str:
        return self.summary["mission"]


def read_run(path: str | Path) -> Run:
    """Reads a run directory. Raises RunError, naming the file, when one is missing or
    does not parse."""
    path = Path(path)
    if not path.is_dir():
        raise RunError(f"{path}: not a directory")
    summary = _json(path / "summary.json")
    if not isinstance(summary, dict) or "mission" not in summary:
        raise RunError(f"{path / 'summary.json'}: not a run's summary (no \"mission\")")
    mission = summary["mission"]
    if mission not in MISSIONS:
        raise RunError(f"{path / 'summary.json'}: unknown mission {mission!r}")
    has = MISSIONS[mission]
    run = Run(
        path=path,
        summary=summary,
        scenario=_toml(path / "scenario.toml"),
        ticks=_ticks(path / "ticks.csv"),
        metrics=_metrics(path / "metrics.csv"),
        events=_events(path / "events.jsonl"),
    )
    if "tracking" in has:
        run.tracking = _filters(path / "tracking.jsonl", {"tick": int, "tracker": str, "target": int})
    if "fusion" in has:
        run.fusion = _filters(path / "fusion.jsonl", {"tick": int, "sensor": int})
        run.graph = _json(path / "graph.json")
    if (path / "wind.csv").exists():
        run.wind = _metrics(path / "wind.csv")
    return run


def read_sweep(path: str | Path) -> pd.DataFrame:
    """A sweep's runs, one row each, from its `results.csv` (the directory that holds it,
    or the file): `point`, `rep`, `run_id`, `seed`, one column per varied key (its values
    as numbers where every one is a number), then each run's figures. `path` is the run's
    directory under `runs/` where it is still there. `df.attrs["varied"]` lists the varied
    keys."""
    path = Path(path)
    file = path if path.is_file() else path / "results.csv"
    if not file.is_file():
        raise RunError(f"{file}: missing (a sweep writes it as its runs finish)")
    try:
        df = pd.read_csv(file, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise RunError(f"{file}: {e}") from e
    cols = list(df.columns)
    if cols[:4] != ["point", "rep", "run_id", "seed"] or "ticks" not in cols:
        raise RunError(f"{file}: not a sweep's results (its header starts {cols[:4]})")
    varied = cols[4 : cols.index("ticks")]
    for c in cols:
        if c in ("point", "run_id", "end_reason"):
            continue
        numbers = _numbers(df[c])
        if numbers is not None:
            df[c] = numbers
        elif c not in varied:
            raise RunError(f"{file}: column {c!r} holds a value that is not a number")
    for c in ("rep", "seed", "ticks"):
        if df[c].isna().any() or (df[c] % 1 != 0).any():
            raise RunError(f"{file}: column {c!r} holds a value that is not a whole number")
        df[c] = df[c].astype("int64")
    runs = file.parent / "runs"
    df["path"] = [str(runs / r) if (runs / r).is_dir() else None for r in df["run_id"]]
    df.attrs["varied"] = varied
    return df


def _numbers(col: pd.Series) -> pd.Series | None:
    """The column as floats (empty cells NaN), or None if a cell is not a number."""
    out = []
    for v in col:
        if v == "":
            out.append(math.nan)
            continue
        try:
            out.append(float(v))
        except ValueError:
            return None
    return pd.Series(out, index=col.index, dtype="float64")


def _text(file: Path) -> str:
    try:
        return file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunError(f"{file}: missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RunError(f"{file}: {e}") from e


def _json(file: Path) -> Any:
    try:
        return json.loads(_text(file))
    except json.JSONDecodeError as e:
        raise RunError(f"{file}: {e}") from e


def _toml(file: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(_text(file))
    except tomllib.TOMLDecodeError as e:
        raise RunError(f"{file}: {e}") from e


def _ticks(file: Path) -> pd.DataFrame:
    text = _text(file)
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise RunError(f"{file}: empty (a run writes its header first)")
    head, body = rows[0], rows[1:]
    if head not in (UAV_HEADER, UAV_HEADER_3D, SENSOR_HEADER):
        raise RunError(f"{file}: unknown header {','.join(head)}")
    for n, r in enumerate(body, start=2):
        if len(r) != len(head):
            raise RunError(f"{file}: line {n} has {len(r)} cells, the header {len(head)}")
    cols = list(zip(*body)) if body else [() for _ in head]
    data: dict[str, Any] = {}
    try:
        for name, cells in zip(head, cols):
            if name == "tick":
                data[name] = np.array([int(c) for c in cells], dtype="int64")
            elif name == "agent":
                data[name] = list(cells)
            elif name == "neighbours":
                data[name] = [tuple(int(j) for j in c.split(";")) if c else () for c in cells]
            else:
                data[name] = np.array([float(c) if c else math.nan for c in cells], dtype="float64")
    except ValueError as e:
        raise RunError(f"{file}: {e}") from e
    df = pd.DataFrame(data, columns=head)
    kind_id = [a.rsplit("-", 1) for a in df["agent"]]
    if any(len(k) != 2 or not k[1].isdigit() for k in kind_id):
        bad = next(a for a, k in zip(df["agent"], kind_id) if len(k) != 2 or not k[1].isdigit())
        raise RunError(f"{file}: agent {bad!r} is not <kind>-<index>")
    df.insert(3, "kind", pd.Categorical([k for k, _ in kind_id]))
    df.insert(4, "id", np.array([int(i) for _, i in kind_id], dtype="int64"))
    if "neighbours" in df:
        # A target row has no neighbours cell of its own: None, not an empty tuple.
        df.loc[df["kind"] != "uav", "neighbours"] = None
    return df


def _metrics(file: Path) -> pd.DataFrame:
    text = _text(file)
    rows = list(csv.reader(text.splitlines()))
    if not rows or rows[0][:2] != ["tick", "t"]:
        raise RunError(f"{file}: not a per-tick file (its header must start tick,t)")
    head, body = rows[0], rows[1:]
    data: dict[str, Any] = {}
    for j, name in enumerate(head):
        cells = []
        for n, r in enumerate(body, start=2):
            if len(r) != len(head):
                raise RunError(f"{file}: line {n} has {len(r)} cells, the header {len(head)}")
            cells.append(r[j])
        try:
            if name == "tick":
                data[name] = np.array([int(c) for c in cells], dtype="int64")
            elif name in METRIC_INTS:
                data[name] = pd.array([int(c) if c else None for c in cells], dtype="Int64")
            else:
                data[name] = np.array([float(c) if c else math.nan for c in cells], dtype="float64")
        except ValueError as e:
            raise RunError(f"{file}: column {name}: {e}") from e
    return pd.DataFrame(data, columns=head)


def _jsonl(file: Path) -> list[dict[str, Any]]:
    out = []
    for n, line in enumerate(_text(file).splitlines(), start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as e:
            raise RunError(f"{file}: line {n}: {e}") from e
        if not isinstance(obj, dict):
            raise RunError(f"{file}: line {n}: not a JSON object")
        out.append(obj)
    return out


def _events(file: Path) -> pd.DataFrame:
    rows = _jsonl(file)
    for n, r in enumerate(rows, start=1):
        if "event" not in r:
            raise RunError(f"{file}: object {n} has no \"event\"")
        t = r.get("tick")
        if t is not None and (isinstance(t, bool) or not isinstance(t, int)):
            raise RunError(f"{file}: object {n}'s \"tick\" is not a whole number")
    df = pd.DataFrame(rows)
    if "event" not in df:
        df["event"] = pd.Series(dtype="str")
    if "tick" in df:
        df["tick"] = df["tick"].astype("Int64")
    return df


def _filters(file: Path, keys: dict[str, type]) -> pd.DataFrame:
    """tracking.jsonl or fusion.jsonl: the key columns typed, every list a numpy array,
    and P, P_prior and R in their square shape (R in tracking.jsonl: one matrix per
    measurement, stacked)."""
    rows = _jsonl(file)
    out = []
    for n, r in enumerate(rows, start=1):
        row: dict[str, Any] = {}
        for k, t in keys.items():
            if k not in r:
                raise RunError(f"{file}: line {n} has no {k!r}")
            row[k] = t(r[k])
        for k, v in r.items():
            if k in keys:
                continue
            try:
                row[k] = _matrix(v) if k in MATRICES else _array(v)
            except ValueError as e:
                raise RunError(f"{file}: line {n}, {k}: {e}") from e
        out.append(row)
    df = pd.DataFrame(out)
    for k, t in keys.items():
        if k in df:
            df[k] = df[k].astype("int64" if t is int else "str")
    return df


def _array(v: Any) -> Any:
    """A list as an array. An empty one is tracking's `z` of a tick without measurements:
    (0, 2), as its measurements are positions."""
    if not isinstance(v, list):
        return v
    return np.zeros((0, 2)) if not v else np.asarray(v, dtype="float64")


def _matrix(v: Any) -> np.ndarray:
    """A row-major square matrix, or a list of them, stacked (tracking's `R`, 2 × 2 per
    measurement: (0, 2, 2) without one)."""
    if isinstance(v, list) and not v:
        return np.zeros((0, 2, 2))
    if isinstance(v, list) and all(isinstance(x, list) for x in v):
        return np.stack([_square(x) for x in v])
    return _square(v)


def _square(v: Any) -> np.ndarray:
    a = np.asarray(v, dtype="float64").ravel()
    d = math.isqrt(a.size)
    if d * d != a.size:
        raise ValueError(f"{a.size} numbers are not a square matrix")
    return a.reshape(d, d)
