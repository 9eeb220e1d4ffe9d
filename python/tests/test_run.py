"""The sweep level: bgn_ensemble.run against the `bgn run` binary, bit for bit."""

import csv
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import bgn_ensemble as bgn

ROOT = pathlib.Path(__file__).resolve().parents[2]

SWEEP = """
t_end = 0.02
lambda = 1.0
output_every = 0.005

[[curves]]
shape = "circle"
radius = [0.3, 0.6]
nodes = [16, 24]

[[curves]]
shape = "flower"
radius = 1.0
petals = 5
amplitude = [0.1, 0.2]
nodes = 32
"""


def bgn_binary():
    """The CLI: $BGN_BIN, else target/{release,debug}/bgn of this checkout."""
    if os.environ.get("BGN_BIN"):
        return os.environ["BGN_BIN"]
    for p in ["target/release/bgn", "target/debug/bgn"]:
        if (ROOT / p).is_file():
            return str(ROOT / p)
    why = "no bgn binary (build it with `cargo build`, or set BGN_BIN)"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{why}: under CI=true a missing binary is a failure, not a skip")
    pytest.skip(why)


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    (d / "sweep.toml").write_text(SWEEP)
    subprocess.run(
        [bgn_binary(), "run", "sweep.toml", "--backend", "cpu", "--precision", "f64", "--out", "out", "--quiet"],
        cwd=d, check=True,
    )
    return d


@pytest.mark.parametrize("table", ["summary", "timeseries", "final_polygons"])
def test_run_equals_the_cli_bit_for_bit(cli_run, table):
    res = bgn.run(str(cli_run / "sweep.toml"), backend="cpu", precision="f64", progress=False)
    header, rows = read_csv(cli_run / "out" / f"{table}.csv")
    cols = getattr(res, table)
    assert list(cols) == header
    for k, name in enumerate(header):
        got = cols[name]
        assert len(got) == len(rows), name
        want = [r[k] for r in rows]
        if got.dtype == object:
            assert [("" if g is None else str(g)) for g in got] == want, name
        elif got.dtype == np.uint64:
            assert [int(g) for g in got] == [int(w) for w in want], name
        elif got.dtype == np.float64:
            # The CSV writes the shortest representation that reads back exactly (repr).
            parsed = np.array([float(w) if w != "" else np.nan for w in want])
            np.testing.assert_array_equal(got, parsed, err_msg=name)
        else:
            assert [str(g).lower() for g in got] == [w.lower() for w in want], name
    if table == "summary":
        assert len(rows) == 6 and set(res.summary["status"]) <= {"done", "extinct"}
        assert res.manifest["complete"] is True


def test_text_dict_and_out(tmp_path, cli_run):
    by_text = bgn.run(SWEEP, backend="cpu", precision="f64", progress=False)
    sweep = {
        "t_end": 0.02, "lambda": 1.0, "output_every": 0.005,
        "curves": [
            {"shape": "circle", "radius": [0.3, 0.6], "nodes": [16, 24]},
            {"shape": "flower", "radius": 1.0, "petals": 5, "amplitude": [0.1, 0.2], "nodes": 32},
        ],
    }
    out = tmp_path / "py-out"
    by_dict = bgn.run(sweep, backend="cpu", precision="f64", out=out, progress=False)
    np.testing.assert_array_equal(by_text.summary["area"], by_dict.summary["area"])
    assert by_text.out is None
    assert (out / "summary.csv").read_bytes() == (cli_run / "out" / "summary.csv").read_bytes()
    assert (out / "manifest.json").is_file()


def test_progress_callback():
    calls = []
    bgn.run(SWEEP, backend="cpu", precision="f64", progress=lambda *a: calls.append(a))
    assert calls and calls[-1][0] == calls[-1][1] == 6  # every curve finished at the end
    assert all(0 <= c[2] <= c[3] for c in calls)


def test_progress_callback_exception_stops_the_run():
    def boom(*a):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        bgn.run(SWEEP, backend="cpu", precision="f64", progress=boom)


def test_sweep_errors_carry_the_cli_message(tmp_path):
    bad = SWEEP.replace("radius = [0.3, 0.6]", "radius = -1.0")
    p = tmp_path / "bad.toml"
    p.write_text(bad)
    with pytest.raises(ValueError) as e:
        bgn.run(str(p), backend="cpu", progress=False)
    msg = str(e.value)
    assert msg.startswith(f"{p}: line 8, column ") and "key `curves[0].radius`" in msg, msg
    if shutil.which(bgn_binary()) or os.path.isfile(bgn_binary()):
        cli = subprocess.run([bgn_binary(), "run", str(p), "--out", str(tmp_path / "o")],
                             capture_output=True, text=True)
        assert cli.returncode == 2 and msg in cli.stderr, cli.stderr
    with pytest.raises(ValueError, match=r"^<sweep>: line 1, column 9: TOML syntax error"):
        bgn.run("t_end = = 1\n", progress=False)


def optional(module):
    """An optional dependency: imported, or the test skips, except under CI=true, where
    .ci/run installs it and a missing one is a failure."""
    if os.environ.get("CI") == "true":
        return __import__(module)
    return pytest.importorskip(module)


def test_to_pandas_groups_the_summary(cli_run):
    optional("pandas")
    res = bgn.run(SWEEP, backend="cpu", precision="f64", progress=False)
    df = res.to_pandas()
    assert list(df.columns) == list(res.summary)
    assert len(df) == 6
    # The columns keep their values and types: the same numbers as the NumPy arrays.
    np.testing.assert_array_equal(df["area"].to_numpy(), res.summary["area"])
    by_shape = df.groupby("shape")["area"].count()
    assert by_shape.to_dict() == {"circle": 4, "flower": 2}
    ts = res.to_pandas("timeseries")
    assert len(ts) == len(res.timeseries["t"]) and len(ts) > 6


def test_progress_true_draws_a_tqdm_bar(capsys):
    optional("tqdm")
    bgn.run(SWEEP, backend="cpu", precision="f64", progress=True)
    err = capsys.readouterr().err
    # The bar's last state: every curve finished at t = t_end.
    assert "6/6 curves" in err and "100%" in err, err


def test_ctrl_c_stops_a_run_with_keyboard_interrupt():
    import _thread
    import threading
    import time

    # Circles of radius 30 (they vanish at t = 450) at J = 512 with tau = 1 / J^2 to
    # t = 50: 16 curves x 1.3e7 steps x 512 nodes = 1e11 node-steps, minutes of work.
    long = """
t_end = 50.0
lambda = 1.0

[[curves]]
shape = "circle"
radius = { from = 30.0, to = 31.5, count = 16 }
nodes = 512
"""
    timer = threading.Timer(0.5, _thread.interrupt_main)
    started = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        bgn.run(long, backend="cpu", precision="f64", progress=False)
    took = time.monotonic() - started
    timer.join()
    assert took < 5.0, f"stopped {took:.1f} s after the start (0.5 s after: the interrupt)"
