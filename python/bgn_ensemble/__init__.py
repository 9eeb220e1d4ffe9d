"""BGN parametric FEM for curve-shortening flow of many closed plane curves, from NumPy.

The sweep level: :func:`run` runs a sweep (a path, TOML text or a dict with the sweep
file's keys, docs/sweeps.md) as ``bgn run`` does and returns its tables as NumPy arrays.

The array level:

- :func:`step_batch` advances a batch of curves by a number of BGN steps and returns the
  new node positions;
- :func:`step_batch_full` also returns every curve's status and diagnostics;
- :class:`Solver` keeps a batch between calls (``advance(steps)``, ``positions()``,
  ``states()``).

A batch is a float64 array ``xy`` of shape ``(N, 2)`` holding every curve's nodes in
order, and an int64 array ``offsets`` of the ``B + 1`` starts of the curves
(``offsets[0] == 0``, ``offsets[B] == N``): curve ``i`` is ``xy[offsets[i]:offsets[i+1]]``.
Curves must be closed counterclockwise polygons with at least 3 nodes, finite
coordinates and no repeated consecutive node; a curve that is not raises ``ValueError``
naming it (``"curve 2 is clockwise ..."``), with the message of ``bgn run``.

The solver runs with the GIL released; Ctrl-C raises ``KeyboardInterrupt`` within about
0.1 s (curves keep the state they reached). ``backend`` is ``"cpu"``, ``"gpu"`` or
``"reference"`` (default: a hardware GPU if there is one, else ``"cpu"``); ``precision``
is ``"f64"`` or ``"f32"`` (default: f32 on the GPU, f64 on the CPU). docs/python.md has
an example.
"""

from __future__ import annotations

import json as _json
import os as _os
import tempfile as _tempfile

import numpy as _np

from . import _bgn_ensemble

__version__ = _bgn_ensemble.__version__

__all__ = ["Result", "Solver", "run", "step_batch", "step_batch_full", "__version__"]


def _columns(raw: dict) -> dict:
    """Column dict from the extension: lists (text, booleans with empty cells) become
    object arrays; numeric columns are NumPy arrays already."""
    return {k: (_np.array(v, dtype=object) if isinstance(v, list) else v) for k, v in raw.items()}


class Result:
    """The outcome of :func:`run`.

    ``summary``, ``timeseries``, ``final_polygons`` and ``snapshots`` map column names to
    NumPy arrays, with the columns of the tables ``bgn run`` writes (docs/outputs.md):
    float64 and uint64 columns as such, text as object arrays of ``str``; an empty cell is
    NaN in a numeric column and ``None`` in a text or boolean one. A table the sweep's
    ``outputs`` leaves out is an empty dict. ``manifest`` is manifest.json as a dict;
    ``out`` the output directory (``None`` when the run wrote into a temporary one).
    """

    def __init__(self, tables: dict, manifest: dict, out):
        self.summary = _columns(tables.get("summary", {}))
        self.timeseries = _columns(tables.get("timeseries", {}))
        self.final_polygons = _columns(tables.get("final_polygons", {}))
        self.snapshots = _columns(tables.get("snapshots", {}))
        self.manifest = manifest
        self.out = out

    def to_pandas(self, table: str = "summary"):
        """The table ``table`` (``"summary"``, ``"timeseries"``, ``"final_polygons"`` or
        ``"snapshots"``) as a pandas DataFrame (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(getattr(self, table))

    def __repr__(self) -> str:
        n = len(next(iter(self.summary.values()), ()))
        return f"Result({n} curves, out={self.out!r})"


def _toml_value(v) -> str:
    """One TOML value: numbers (repr, exact), strings and keys quoted as JSON does (a
    subset of TOML's basic strings), lists and inline tables."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, _np.integer, _np.floating)):
        x = v.item() if isinstance(v, _np.generic) else v
        if isinstance(x, float) and not _np.isfinite(x):
            return "nan" if x != x else ("inf" if x > 0 else "-inf")
        return repr(x)
    if isinstance(v, str):
        return _json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple, _np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"a sweep value must be a number, string, bool, list or dict, got {type(v).__name__}")


def _toml(sweep: dict) -> str:
    """The sweep dict as TOML text, keys in the dict's order (the order of a family's keys
    is the order of its parameter grid, as in a file): plain keys first, then every list
    of dicts (``curves``) as an array of tables."""
    head, tables = [], []
    for k, v in sweep.items():
        key = _json.dumps(str(k))
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tables.append(f"\n[[{key}]]")
                tables.extend(f"{_json.dumps(str(a))} = {_toml_value(b)}" for a, b in x.items())
        else:
            head.append(f"{key} = {_toml_value(v)}")
    return "\n".join(head + tables) + "\n"


def _tqdm_progress():
    """A callback drawing a tqdm bar over the planned node-steps, or None without tqdm."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None, None
    bar = tqdm(total=1.0, unit="work", bar_format="{l_bar}{bar}| {postfix}")

    def update(finished, curves, done, total, t):
        bar.n = done / total if total else 1.0
        bar.set_postfix_str(f"{finished}/{curves} curves, t = {t:.4g}", refresh=True)

    return update, bar


def run(sweep, backend=None, precision=None, out=None, progress=True):
    """Runs a sweep as ``bgn run`` does and returns a :class:`Result`.

    ``sweep`` is a path (``str`` ending in ``.toml`` or an ``os.PathLike``), TOML text, or
    a dict with the sweep file's keys (written out as TOML; an error's line and column
    then refer to that text). File curves are relative to the sweep file's directory, or
    to the working directory for text and dicts. ``backend`` and ``precision`` override
    the sweep's own, as ``--backend`` and ``--precision`` do.

    ``out``: the output directory (tables, manifest.json, plots), as ``--out``; without
    it the run writes into a temporary directory that is removed afterwards. The tables
    are read back from the files by the crate's own table reader, so the numbers are those
    of the files, bit for bit.

    ``progress``: ``True`` draws a tqdm bar when tqdm is installed, ``False`` or ``None``
    nothing, and a callable is called at every output time as
    ``progress(finished_curves, curves, work_done, work_total, t)`` (an exception from it
    stops the run and is raised).

    Raises ``ValueError`` for an invalid sweep, with the CLI's message (``path: line L,
    column C: key `k`: ...``), ``RuntimeError`` when the backend cannot start or a file
    cannot be written, ``KeyboardInterrupt`` on Ctrl-C (within about 0.1 s; with ``out``
    given, ``bgn run --resume OUT`` continues the run).
    """
    text = path = None
    if isinstance(sweep, dict):
        text = _toml(sweep)
    elif isinstance(sweep, _os.PathLike) or (
        isinstance(sweep, str) and "\n" not in sweep and (sweep.endswith(".toml") or _os.path.isfile(sweep))
    ):
        path = _os.fspath(sweep)
    elif isinstance(sweep, str):
        text = sweep
    else:
        raise TypeError(f"sweep must be a path, TOML text or a dict, got {type(sweep).__name__}")
    bar = None
    if progress is True:
        progress, bar = _tqdm_progress()
    elif progress is False:
        progress = None
    try:
        if out is None:
            with _tempfile.TemporaryDirectory(prefix="bgn-") as tmp:
                tables, manifest = _bgn_ensemble.run_sweep(
                    text, path, _os.getcwd(), _os.path.join(tmp, "out"), backend, precision, progress
                )
        else:
            tables, manifest = _bgn_ensemble.run_sweep(
                text, path, _os.getcwd(), _os.fspath(out), backend, precision, progress
            )
    finally:
        if bar is not None:
            bar.close()
    return Result(tables, _json.loads(manifest), out)


def _states(raw: dict) -> dict:
    """The per-curve state columns, ``status`` as an object array of labels."""
    out = dict(raw)
    out["status"] = _np.array(raw["status"], dtype=object)
    return out


def step_batch(xy, offsets, tau, steps, backend=None, precision=None):
    """Advances every curve of the batch ``(xy, offsets)`` by ``steps`` BGN steps.

    ``tau`` is the time step: a number, or a float64 array of shape ``(B,)`` with one per
    curve. Returns the new positions as a new float64 array of shape ``(N, 2)``; ``xy`` is
    not changed. A curve that fails or vanishes before its last step (see
    :func:`step_batch_full` for its status) keeps the polygon of the step where it stopped.

    Raises ``ValueError`` for invalid arrays (shape, dtype, offsets, a non-finite
    coordinate, fewer than 3 nodes, a clockwise curve: the message names the curve) or an
    invalid ``tau``/``backend``/``precision``; ``RuntimeError`` when the backend cannot run
    (no GPU adapter); ``KeyboardInterrupt`` on Ctrl-C.
    """
    return _bgn_ensemble.step_batch(xy, offsets, tau, steps, backend, precision)


def step_batch_full(xy, offsets, tau, steps, backend=None, precision=None):
    """Like :func:`step_batch`, and also returns each curve's state: ``(positions, states)``.

    ``states`` maps column names to arrays of length ``B``: ``status`` (object array of
    labels: ``"done"``, ``"extinct"``, ``"failed: ..."``, as in summary.csv), ``step``
    and ``status_step`` (uint64: steps taken, and the step at which the status became
    final), ``area0``, ``area``, ``length``, ``min_edge``, ``max_edge``, ``max_curvature``
    and ``max_mesh_ratio`` (float64).
    """
    pos, raw = _bgn_ensemble.step_batch_full(xy, offsets, tau, steps, backend, precision)
    return pos, _states(raw)


class Solver:
    """A batch of curves kept between calls, on the device of its backend.

    ``Solver(xy, offsets, tau, backend=None, precision=None)`` checks the batch as
    :func:`step_batch` does. ``advance(steps)`` takes ``steps`` more steps on every curve
    that has not failed or vanished; ``advance(a)`` then ``advance(b)`` gives the same
    numbers as ``step_batch(..., a + b)``. After a ``KeyboardInterrupt`` the solver keeps
    the state the curves reached, and the next ``advance`` also takes the steps left.

    The batch is loaded into the backend once (on the GPU: uploaded once) and stays there:
    ``advance`` steps it in place and only ``positions()`` reads the polygons back.
    """

    def __init__(self, xy, offsets, tau, backend=None, precision=None):
        self._inner = _bgn_ensemble.Solver(xy, offsets, tau, backend, precision)

    def advance(self, steps: int) -> None:
        """Takes ``steps`` more BGN steps (GIL released; Ctrl-C raises KeyboardInterrupt)."""
        self._inner.advance(steps)

    def positions(self):
        """The current node positions: a new float64 array of shape ``(N, 2)``, read back
        from the backend (once per ``advance``, however often it is called)."""
        return self._inner.positions()

    def states(self) -> dict:
        """Each curve's status and diagnostics, as :func:`step_batch_full` returns them."""
        return _states(self._inner.states())

    @property
    def backend(self) -> str:
        """The backend that runs: ``"cpu"``, ``"gpu"`` or ``"reference"``."""
        return self._inner.backend

    @property
    def precision(self) -> str:
        """The arithmetic precision: ``"f64"`` or ``"f32"``."""
        return self._inner.precision

    @property
    def device(self) -> str:
        """The device the backend runs on."""
        return self._inner.device

    def __len__(self) -> int:
        return self._inner.curves

    def __repr__(self) -> str:
        return f"Solver({len(self)} curves, backend={self.backend!r}, precision={self.precision!r})"
