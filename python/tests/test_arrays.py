"""The array level: step_batch, step_batch_full and Solver against an independent BGN
step written here in NumPy (SPEC §2), error messages and Ctrl-C."""

import os
import threading
import time
import _thread

import numpy as np
import pytest

import bgn_ensemble as bgn


def bgn_step(x, tau):
    """One BGN step of the closed counterclockwise polygon x (J, 2), SPEC §2: the dense
    2J x 2J system for the increment, solved by numpy.linalg.solve."""
    j = len(x)
    h = x - np.roll(x, 1, axis=0)  # h[j] = X_j - X_{j-1}
    le = np.linalg.norm(h, axis=1)
    a = 1.0 / le
    t = h / le[:, None]
    a_next = np.roll(a, -1)  # a_{j+1}
    l = (le + np.roll(le, -1)) / 2
    diff = np.roll(x, -1, axis=0) - np.roll(x, 1, axis=0)
    w = np.stack([diff[:, 1], -diff[:, 0]], axis=1) / 2  # R(a, b) = (b, -a)
    m = np.zeros((2 * j, 2 * j))
    for k in range(j):
        s = slice(2 * k, 2 * k + 2)
        m[s, s] = np.outer(w[k], w[k]) / (tau * l[k]) + (a[k] + a_next[k]) * np.eye(2)
        prev, nxt = (k - 1) % j, (k + 1) % j
        m[s, 2 * prev : 2 * prev + 2] -= a[k] * np.eye(2)
        m[s, 2 * nxt : 2 * nxt + 2] -= a_next[k] * np.eye(2)
    rhs = (np.roll(t, -1, axis=0) - t).reshape(-1)
    d = np.linalg.solve(m, rhs).reshape(j, 2)
    return x + d


def ellipse(j, a, b, centre=(0.0, 0.0), phase=0.0):
    th = 2 * np.pi * (np.arange(j) + phase) / j
    return np.stack([centre[0] + a * np.cos(th), centre[1] + b * np.sin(th)], axis=1)


def flower(j):
    th = 2 * np.pi * np.arange(j) / j
    r = 1.0 + 0.3 * np.cos(5 * th)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def batch():
    curves = [ellipse(24, 1.0, 0.5), flower(40), ellipse(7, 0.8, 0.8, (3.0, -1.0), 0.3)]
    xy = np.concatenate(curves)
    offsets = np.cumsum([0] + [len(c) for c in curves]).astype(np.int64)
    return curves, xy, offsets


def need_gpu():
    """Skips a GPU test where no adapter can run it, except under CI=true (lavapipe is
    installed there), where that is a failure."""
    try:
        bgn.Solver(ellipse(8, 1.0, 1.0), np.array([0, 8]), 1e-3, backend="gpu", precision="f64")
    except RuntimeError as e:
        if os.environ.get("CI") == "true":
            pytest.fail(f"no GPU with f64 under CI=true: {e}")
        pytest.skip(f"no GPU with f64: {e}")


@pytest.mark.parametrize("backend", ["cpu", "reference", "gpu"])
def test_step_batch_matches_an_independent_bgn_step(backend):
    if backend == "gpu":
        need_gpu()
    curves, xy, offsets = batch()
    taus = np.array([1e-3, 5e-4, 2e-3])
    steps = 10
    new = bgn.step_batch(xy, offsets, taus, steps, backend=backend, precision="f64")
    assert new.shape == xy.shape and new.dtype == np.float64
    for i, c in enumerate(curves):
        ref = c
        for _ in range(steps):
            ref = bgn_step(ref, taus[i])
        got = new[offsets[i] : offsets[i + 1]]
        err = np.max(np.abs(got - ref))
        assert err <= 1e-11, f"curve {i}: max |x - x_ref| = {err:.3e}"
        # The curve moved: a check that cannot pass on the input itself.
        assert np.max(np.abs(got - c)) > 1e-4
    # The input is not changed.
    np.testing.assert_array_equal(xy, np.concatenate(curves))


def test_scalar_tau_and_full_states():
    curves, xy, offsets = batch()
    pos, states = bgn.step_batch_full(xy, offsets, 1e-3, 5, backend="cpu", precision="f64")
    np.testing.assert_array_equal(pos, bgn.step_batch(xy, offsets, 1e-3, 5, backend="cpu", precision="f64"))
    assert list(states["status"]) == ["done"] * 3
    assert states["status"].dtype == object
    np.testing.assert_array_equal(states["step"], [5, 5, 5])
    for i in range(3):
        c = pos[offsets[i] : offsets[i + 1]]
        area = 0.5 * np.sum(np.roll(c, 1, axis=0)[:, 0] * c[:, 1] - c[:, 0] * np.roll(c, 1, axis=0)[:, 1])
        assert abs(states["area"][i] - area) <= 1e-12 * abs(area)
        assert states["area"][i] < states["area0"][i]


def test_solver_advance_in_parts_equals_one_call():
    _, xy, offsets = batch()
    one = bgn.step_batch(xy, offsets, 1e-3, 30, backend="cpu", precision="f64")
    s = bgn.Solver(xy, offsets, 1e-3, backend="cpu", precision="f64")
    assert len(s) == 3 and s.backend == "cpu" and s.precision == "f64"
    np.testing.assert_array_equal(s.positions(), xy)
    s.advance(10)
    s.advance(20)
    np.testing.assert_array_equal(s.positions(), one)
    st = s.states()
    np.testing.assert_array_equal(st["step"], [30, 30, 30])
    assert list(st["status"]) == ["done"] * 3


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_gpu_solver_resident_in_parts_equals_one_call(precision):
    # The GPU Solver keeps its batch on the device between advance calls; reading the
    # positions back between them changes nothing either.
    need_gpu()
    _, xy, offsets = batch()
    one = bgn.step_batch(xy, offsets, 1e-3, 30, backend="gpu", precision=precision)
    s = bgn.Solver(xy, offsets, 1e-3, backend="gpu", precision=precision)
    s.advance(10)
    mid = s.positions()
    assert np.max(np.abs(mid - xy)) > 1e-4
    s.advance(5)
    s.advance(15)
    np.testing.assert_array_equal(s.positions(), one)
    assert list(s.states()["status"]) == ["done"] * 3


def test_extinct_curve_is_reported_and_frozen():
    # A circle of radius 0.1 vanishes at t = r^2 / 2 = 0.005, well before 100 steps of 1e-4.
    c = ellipse(16, 0.1, 0.1)
    xy = np.concatenate([c, ellipse(16, 1.0, 1.0)])
    offsets = np.array([0, 16, 32], dtype=np.int64)
    pos, st = bgn.step_batch_full(xy, offsets, 1e-4, 100, backend="cpu", precision="f64")
    assert st["status"][0] == "extinct" and st["status"][1] == "done"
    assert st["step"][0] < 100 and st["step"][1] == 100
    assert np.all(np.isfinite(pos))


def ccw_square():
    return np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda sq: (np.concatenate([sq, sq[::-1]]), [0, 4, 8]), "curve 1 is clockwise"),
        (lambda sq: (np.concatenate([sq, sq[:2]]), [0, 4, 6]), "curve 1 has 2 nodes; a closed polygon needs at least 3"),
        (lambda sq: (np.where(np.arange(8)[:, None] == 6, np.nan, np.concatenate([sq, sq + 2])), [0, 4, 8]),
         "curve 1 node 2 has a non-finite coordinate"),
        (lambda sq: (sq, [0, 3]), "offsets must start at 0 and end at N = 4"),
        (lambda sq: (np.concatenate([sq, sq + 2]), [0, 5, 4, 8]), "curve 1: offsets must not decrease"),
        (lambda sq: (sq.reshape(2, 4), [0, 2]), "xy must have shape (N, 2), got (2, 4)"),
        (lambda sq: (sq.astype(np.float32), [0, 4]), "xy must be a float64 NumPy array of shape (N, 2), got a ndarray of dtype float32"),
        (lambda sq: (sq, np.array([0, 4], dtype=np.int32)), "offsets must be a 1-D int64 NumPy array"),
    ],
)
def test_invalid_batches_raise_value_error_naming_the_curve(make, message):
    xy, offsets = make(ccw_square())
    offsets = np.asarray(offsets) if isinstance(offsets, np.ndarray) else np.array(offsets, dtype=np.int64)
    with pytest.raises(ValueError) as e:
        bgn.step_batch(xy, offsets, 1e-3, 1, backend="cpu")
    assert message in str(e.value)
    with pytest.raises(ValueError) as e:
        bgn.Solver(xy, offsets, 1e-3, backend="cpu")
    assert message in str(e.value)


def test_invalid_parameters():
    xy, offsets = ccw_square(), np.array([0, 4], dtype=np.int64)
    for tau, message in [(-1.0, "curve 0: time step tau = -1 is invalid"),
                         (np.array([1e-3, 1e-3]), "tau must be a number or have shape (B,) = (1,), got (2,)")]:
        with pytest.raises(ValueError, match=None) as e:
            bgn.step_batch(xy, offsets, tau, 1, backend="cpu")
        assert message in str(e.value)
    with pytest.raises(ValueError) as e:
        bgn.step_batch(xy, offsets, 1e-3, 1, backend="tpu")
    assert "unknown backend `tpu` (expected gpu, cpu or reference)" in str(e.value)
    with pytest.raises(ValueError) as e:
        bgn.step_batch(xy, offsets, 1e-3, 1, backend="cpu", precision="f16")
    assert "precision:" in str(e.value)


def big_batch():
    curves = [ellipse(256, 1.0 + 0.01 * k, 0.7) for k in range(64)]
    xy = np.concatenate(curves)
    offsets = np.cumsum([0] + [len(c) for c in curves]).astype(np.int64)
    return xy, offsets


def test_ctrl_c_raises_keyboard_interrupt_and_keeps_the_state():
    xy, offsets = big_batch()
    s = bgn.Solver(xy, offsets, 1e-7, backend="cpu", precision="f64")
    # Far more steps than run in the test's time: only an interrupt ends the call early.
    timer = threading.Timer(0.5, _thread.interrupt_main)
    started = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        s.advance(10_000_000)
    took = time.monotonic() - started
    timer.join()
    assert took < 5.0, f"stopped {took:.1f} s after the start (0.5 s after: the interrupt)"
    st = s.states()
    taken = st["step"]
    assert np.all(taken > 0) and np.all(taken < 10_000_000)
    assert set(st["status"]) == {"running"}
    assert np.all(np.isfinite(s.positions()))


def test_gil_is_released_while_the_solver_runs():
    xy, offsets = big_batch()

    def run_with_a_ticker(steps):
        ticks = []
        stop = threading.Event()

        def tick():
            while not stop.is_set():
                ticks.append(time.monotonic())
                time.sleep(0.01)

        t = threading.Thread(target=tick)
        started = time.monotonic()
        t.start()
        try:
            bgn.step_batch(xy, offsets, 1e-7, steps, backend="cpu", precision="f64")
        finally:
            took = time.monotonic() - started
            stop.set()
            t.join()
        return started, took, ticks

    # The run must last long enough to tell: grow it until it takes 0.3 s, whatever the
    # machine's speed (2,000 steps take 0.1-0.3 s on a 2-core machine).
    steps = 2000
    started, took, ticks = run_with_a_ticker(steps)
    while took < 0.3 and steps < 2_000_000:
        steps *= 4
        started, took, ticks = run_with_a_ticker(steps)
    # With the GIL held for the whole call the thread could not tick during it.
    during = [x for x in ticks if x < started + took - 0.05]
    assert took > 0.3, f"{steps} steps took {took:.2f} s: too short to tell"
    assert len(during) >= 5, f"{len(during)} ticks in {took:.2f} s"
