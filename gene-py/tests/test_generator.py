"""gene.Generator: the online loop through Python, its errors, determinism, the validity
callable (raising, re-entrant) and the GIL released during refits."""

from __future__ import annotations

import _thread
import copy
import math
import pickle
import signal
import threading

import numpy as np
import pytest

import gene

# The constructor's documented defaults (gene/_gene.pyi, README), checked against `config`.
DEFAULTS = {
    "period": 200,
    "p": 0.8,
    "latent_dim": 1,
    "seed": 0,
    "mode": "gene",
    "output": "decoded",
    "bandwidth": 0.05,
    "epsilon": 0.1,
    "candidates": 0,
    "buffer_capacity": 20000,
    "max_tries_per_state": 1000,
    "replacement_rounds": 10,
    "vae_learning_rate": 1e-3,
    "vae_epochs": 3,
    "vae_batch_size": 16,
    "vae_kl_weight": 1e-3,
}


def walk(g: gene.Generator, episodes: int, seed: int, steps: int = 30) -> None:
    """Random walks on [0, 1]^2 from (0.1, 0.1) (or the generated start); success when
    x + y > 1.4 (the gene-host doc example, in Python)."""
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        s = g.next_start()
        s = np.array([0.1, 0.1], np.float32) if s is None else s
        success = False
        for _ in range(steps):
            s = np.clip(s + 0.1 * (rng.random(2) - 0.5), 0.0, 1.0).astype(np.float32)
            g.observe(s)
            if s.sum() > 1.4:
                success = True
                break
        g.end_episode(success)


def test_defaults_are_the_documented_ones_and_gene_hosts():
    from gene._gene import _host_defaults

    config = gene.Generator(3).config
    assert config == _host_defaults(3)
    assert config.pop("state_dim") == 3
    assert config.keys() == DEFAULTS.keys()
    for k, v in DEFAULTS.items():
        assert config[k] == (v if isinstance(v, str) else pytest.approx(v, rel=1e-6)), k


def test_a_run_refits_every_period_and_reports():
    g = gene.Generator(2, period=20, seed=1)
    assert g.last_refit is None and g.starts.shape == (0, 2)
    assert g.next_start() is None  # no starts before the first refit
    walk(g, 60, seed=0)
    stats = g.stats
    assert (stats.episodes, stats.refits, stats.starts) == (60, 3, 20)
    # The buffers are cleared by a refit: the 60th episode refit, so nothing is buffered now.
    assert (stats.failed_buffered, stats.successful_buffered) == (0, 0)
    r = g.last_refit
    assert (r.refit, r.episode, r.starts) == (3, 60, 20)
    assert r.failed + r.successful > 0
    assert math.isfinite(r.reconstruction_mse) and r.spread_in_bandwidths > 0
    assert r.tries >= r.starts
    starts = g.starts
    assert starts.dtype == np.float32 and starts.shape == (20, 2)
    assert np.isfinite(starts).all()
    blob = g.save_model()
    assert isinstance(blob, bytes) and blob[:4] == b"GENE"
    assert "refits=3" in repr(stats) and "refit=3" in repr(r)


def test_snapshots_pickle_copy_and_read_back_from_their_repr():
    g = gene.Generator(2, period=20, seed=1)
    walk(g, 40, seed=0)
    for snap in (g.stats, g.last_refit):
        for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
            back = pickle.loads(pickle.dumps(snap, protocol))
            assert type(back) is type(snap) and back == snap, protocol
        assert copy.copy(snap) == snap and copy.deepcopy(snap) == snap
        # The repr is the constructor's call, every attribute in order.
        assert eval(repr(snap), {"Stats": gene.Stats, "RefitReport": gene.RefitReport}) == snap
    # A changed field is a different snapshot.
    s = g.stats
    assert gene.Stats(*pickle.loads(pickle.dumps(s)).__reduce__()[1]) == s
    fields = list(s.__reduce__()[1])
    fields[0] += 1
    assert gene.Stats(*fields) != s and gene.Stats(*fields).episodes == s.episodes + 1


def test_next_start_follows_p():
    always = gene.Generator(2, period=10, p=1.0)
    never = gene.Generator(2, period=10, p=0.0)
    for g in (always, never):
        walk(g, 10, seed=3)
    starts = always.starts
    got = [always.next_start() for _ in range(25)]
    assert all(s is not None and s.dtype == np.float32 and s.shape == (2,) for s in got)
    # It cycles through the period's starts in order.
    np.testing.assert_array_equal(np.stack(got[:10]), starts)
    np.testing.assert_array_equal(got[10], starts[0])
    assert all(never.next_start() is None for _ in range(25))


def test_same_seed_same_starts_other_seed_other_starts():
    def run(seed: int):
        g = gene.Generator(2, period=15, seed=seed)
        walk(g, 45, seed=7)
        return g.starts, g.save_model(), [g.next_start() for _ in range(30)]

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]
    assert all((x is None and y is None) or np.array_equal(x, y) for x, y in zip(a[2], b[2]))
    assert not np.array_equal(a[0], c[0])


def test_float64_lists_and_strided_views_observe_the_same_values():
    states = np.random.default_rng(0).random((40, 2)).astype(np.float32)

    def run(convert):
        g = gene.Generator(2, period=4, seed=2)
        for i, s in enumerate(states):
            g.observe(convert(s))
            if i % 10 == 9:
                g.end_episode(i % 20 == 19)
        return g.save_model()

    base = run(lambda s: s)
    assert run(lambda s: s.astype(np.float64)) == base
    assert run(lambda s: [float(v) for v in s]) == base
    # A strided view (every other element of a longer array).
    assert run(lambda s: np.repeat(s, 2)[::2]) == base
    # A read-only array is fine (read, never written).
    def readonly(s):
        s = s.copy()
        s.flags.writeable = False
        return s
    assert run(readonly) == base


@pytest.mark.parametrize(
    "kwargs",
    [
        {"state_dim": 0},
        {"state_dim": 65},
        {"state_dim": -1},
        {"period": 0},
        {"period": 100_001},
        {"p": -0.1},
        {"p": 1.5},
        {"p": float("nan")},
        {"p": float("inf")},
        {"latent_dim": 0},
        {"latent_dim": 9},
        {"seed": -1},
        {"seed": 2**64},
        {"mode": "ppo"},
        {"output": "best"},
        {"bandwidth": 0.0},
        {"bandwidth": 1e4},
        {"bandwidth": float("nan")},
        {"epsilon": -1.0},
        {"epsilon": float("inf")},
        {"candidates": -1},
        {"candidates": 1_000_001},
        {"buffer_capacity": 0},
        {"max_tries_per_state": 0},
        {"period": 100_000, "max_tries_per_state": 100_000},
        {"replacement_rounds": 101},
        {"vae_learning_rate": 0.0},
        {"vae_learning_rate": 2.0},
        {"vae_learning_rate": float("nan")},
        {"vae_epochs": 0},
        {"vae_batch_size": 0},
        {"vae_kl_weight": -1.0},
        {"vae_kl_weight": float("nan")},
    ],
)
def test_bad_settings_raise_value_error(kwargs):
    kwargs = {"state_dim": 2, **kwargs}
    state_dim = kwargs.pop("state_dim")
    with pytest.raises(ValueError):
        gene.Generator(state_dim, **kwargs)


@pytest.mark.parametrize(
    "kwargs", [{"period": 2.5}, {"p": "0.5"}, {"mode": 1}, {"seed": 1.0}, {"nonsense": 1}]
)
def test_settings_of_the_wrong_type_raise_type_error(kwargs):
    with pytest.raises(TypeError):
        gene.Generator(2, **kwargs)


@pytest.mark.parametrize(
    "state",
    [
        [0.5],
        [0.5, 0.5, 0.5],
        [],
        [[0.5, 0.5]],
        np.zeros((2, 2), np.float32),
        [float("nan"), 0.5],
        [0.5, float("inf")],
        np.array([1e39, 0.5]),  # finite in float64, inf in float32
        ["a", "b"],
        None,
    ],
)
@pytest.mark.filterwarnings("ignore:overflow encountered in cast")
def test_bad_states_raise_value_error_and_record_nothing(state):
    g = gene.Generator(2, period=1)
    with pytest.raises(ValueError):
        g.observe(state)
    g.observe([0.5, 0.5])
    g.end_episode(False)
    assert g.last_refit.failed == 1  # only the good state


@pytest.mark.parametrize(
    "kwargs",
    [
        {"state_dim": 2**200},
        {"period": 2**200},
        {"period": -(2**200)},
        {"seed": 2**200},
        {"candidates": 2**128},
        {"vae_batch_size": -(2**127) - 1},
        {"p": 10**400},  # beyond float64
        {"bandwidth": -(10**400)},
    ],
)
def test_huge_ints_are_out_of_range_not_an_overflow(kwargs):
    kwargs = {"state_dim": 2, **kwargs}
    state_dim = kwargs.pop("state_dim")
    with pytest.raises(ValueError, match="must be"):
        gene.Generator(state_dim, **kwargs)


@pytest.mark.parametrize("kwargs", [{"period": True}, {"seed": False}, {"latent_dim": True}])
def test_a_bool_is_not_an_int_setting(kwargs):
    with pytest.raises(TypeError, match="bool"):
        gene.Generator(2, **kwargs)
    with pytest.raises(TypeError, match="bool"):
        gene.Generator(True)
    # As NumPy's bool already was.
    with pytest.raises(TypeError):
        gene.Generator(2, period=np.True_)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"p": True},
        {"bandwidth": False},
        {"epsilon": True},
        {"vae_learning_rate": np.True_},
        {"vae_kl_weight": np.False_},
    ],
)
def test_a_bool_is_not_a_float_setting(kwargs):
    with pytest.raises(TypeError, match="bool"):
        gene.Generator(2, **kwargs)


def test_float_settings_take_ints_and_numpy_floats():
    config = gene.Generator(2, p=1, bandwidth=np.float32(0.1), epsilon=np.float64(0.0)).config
    assert config["p"] == 1.0 and config["epsilon"] == 0.0
    assert abs(config["bandwidth"] - 0.1) < 1e-7


def test_float_settings_are_shown_as_given_in_errors():
    with pytest.raises(ValueError) as info:
        gene.Generator(2, bandwidth=1e-300)
    # The value as given and the bounds as documented, not 300 zeros or 9.99999997e-7.
    assert str(info.value) == "bandwidth must be finite and in [1e-6, 1000.0], got 1e-300"
    with pytest.raises(ValueError, match=r"got 1\.5e60$"):
        gene.Generator(2, epsilon=1.5e60)
    # -0 reads as 0.
    config = gene.Generator(2, p=-0.0, epsilon=-0.0, vae_kl_weight=-0.0).config
    for k in ("p", "epsilon", "vae_kl_weight"):
        assert config[k] == 0.0 and math.copysign(1.0, config[k]) == 1.0, k


def test_unaligned_and_odd_strided_float32_views_are_read_right():
    values = np.array([1.5, -2.25, 3.125], np.float32)

    def seen(state) -> list[float]:
        g = gene.Generator(3, period=1, output="nearest-buffered", seed=0)
        g.observe(state)
        g.end_episode(False)
        return g.starts[0].tolist()  # the one buffered state

    buffer = bytearray(64)
    # float32s 6 bytes apart (a packed record's field), and 4 apart from an odd offset.
    for offset, stride in ((0, 6), (1, 4), (3, 7)):
        view = np.ndarray((3,), np.float32, buffer=buffer, offset=offset, strides=(stride,))
        view[:] = values
        assert not view.flags.aligned or not view.flags.c_contiguous
        assert seen(view) == values.tolist(), (offset, stride)


@pytest.mark.parametrize(
    "state",
    [
        np.array([0.5 + 1j, 0.5]),  # NumPy's cast would drop the imaginary part
        np.array([0.5, 0.5], np.complex64),
        np.array(["2020-01-01", "2020-01-02"], "datetime64[D]"),
        np.array([1, 2], "timedelta64[s]"),
        np.zeros(2, [("x", "f4")]),
    ],
)
def test_states_of_a_non_real_dtype_raise_type_error_and_record_nothing(state):
    g = gene.Generator(2, period=1)
    with pytest.raises(TypeError, match="real numbers"):
        g.observe(state)
    g.observe([0.5, 0.5])
    g.end_episode(False)
    assert g.last_refit.failed == 1  # only the good state


def test_a_generator_can_be_weakly_referenced():
    import gc
    import weakref

    g = gene.Generator(2)
    ref = weakref.ref(g)
    assert ref() is g
    del g
    gc.collect()
    assert ref() is None


def test_other_bad_arguments():
    g = gene.Generator(2)
    with pytest.raises(TypeError):
        g.set_validity(3)
    with pytest.raises(TypeError):
        g.end_episode("yes")
    with pytest.raises(gene.NoModelError):
        g.save_model()


def test_error_hierarchy():
    for e in (
        gene.TrainingFailedError,
        gene.TooManyRejectionsError,
        gene.NoModelError,
        gene.ReentrantCallError,
        gene.ValidityCallbackError,
        gene.ProjectionCallbackError,
        gene.InternalError,
    ):
        assert issubclass(e, gene.GeneError) and e.__module__ == "gene"
    assert issubclass(gene.TrainingDivergedError, gene.TrainingFailedError)
    assert issubclass(gene.GeneError, Exception) and not issubclass(gene.GeneError, ValueError)


def test_a_diverging_vae_raises_training_diverged_and_the_next_period_retries():
    # The largest learning rate accepted diverges on some seeds (as in gene's C test): find one.
    diverged = 0
    for seed in range(16):
        g = gene.Generator(2, period=30, seed=seed, vae_learning_rate=1.0, vae_batch_size=4)
        rng = np.random.default_rng(seed)

        def episode(e: int) -> None:
            success = e % 3 == 0
            for _ in range(30):
                x = 0.5 + 0.5 * rng.random() if success else 0.6 * rng.random()
                g.observe([x, x])
            g.end_episode(success)

        for e in range(29):
            episode(e)
        try:
            episode(29)
        except gene.TrainingDivergedError:
            diverged += 1
            stats = g.stats
            assert (stats.episodes, stats.refits, stats.starts) == (30, 0, 0)
            with pytest.raises(gene.NoModelError):
                g.save_model()
            episode(0)  # usable: recorded, no refit due
            assert g.stats.episodes == 31
            break
    assert diverged == 1


def test_too_many_rejections_is_typed():
    # One draw allowed per state and epsilon 0 (M = max f, so the top candidate is always
    # rejected): the budget runs out.
    g = gene.Generator(2, period=10, max_tries_per_state=1, epsilon=0.0, seed=0)
    with pytest.raises(gene.TooManyRejectionsError):
        walk(g, 10, seed=0)
    assert g.stats.refits == 0 and g.stats.episodes == 10


def test_validity_refusals_are_counted_and_replaced():
    g = gene.Generator(2, period=20, seed=4)
    seen = []

    def valid(state):
        assert state.dtype == np.float32 and state.shape == (2,)
        seen.append(state.copy())
        return bool(state[0] < state[1])

    g.set_validity(valid)
    walk(g, 20, seed=1)
    r = g.last_refit
    assert r.checked >= r.starts == 20 and r.refused > 0
    # Decoded states are counted; the fallback's buffered states are checked uncounted.
    assert r.checked <= len(seen)
    assert (g.starts[:, 0] < g.starts[:, 1]).all()
    assert g.stats.refusal_rate == pytest.approx(r.refused / r.checked)


class Boom(Exception):
    pass


def test_a_raising_validity_callable_fails_the_refit_cleanly():
    g = gene.Generator(2, period=10, seed=0)
    walk(g, 10, seed=0)
    before = g.starts
    calls = []

    def valid(state):
        calls.append(1)
        raise Boom("no")

    g.set_validity(valid)
    with pytest.raises(gene.ValidityCallbackError) as info:
        walk(g, 10, seed=1)
    assert isinstance(info.value.__cause__, Boom)
    assert len(calls) == 1  # abandoned at the first raise
    stats = g.stats
    assert (stats.episodes, stats.refits) == (20, 1)
    assert stats.failed_buffered + stats.successful_buffered > 0  # kept for the retry
    np.testing.assert_array_equal(g.starts, before)
    # A callable without a truth value is a failure of the same kind.
    g.set_validity(lambda s: np.array([True, False]))
    with pytest.raises(gene.ValidityCallbackError) as info:
        walk(g, 10, seed=2)
    assert isinstance(info.value.__cause__, ValueError)
    # A KeyboardInterrupt (not an Exception) passes through as it is, the refit abandoned too.
    def interrupt(state):
        raise KeyboardInterrupt

    g.set_validity(interrupt)
    with pytest.raises(KeyboardInterrupt):
        walk(g, 10, seed=2)
    assert g.stats.refits == 1
    # The next period retries with a working callable.
    g.set_validity(lambda s: True)
    walk(g, 10, seed=3)
    assert g.stats.refits == 2 and g.last_refit.episode == 50


def test_projected_states_are_counted_handed_out_projected_and_non_finite_ones_refused():
    g = gene.Generator(2, period=20, seed=4)
    calls = []

    def project(state):
        # Clamps x into [0, 0.13] in place; poisons y of states with x in (0.12, 0.13] (this
        # walk's decoded states have x in about [0.09, 0.15]).
        assert state.dtype == np.float32 and state.shape == (2,)
        calls.append(state.copy())
        if state[0] > 0.13:
            state[0] = 0.13
            return state
        if state[0] > 0.12:
            return [float(state[0]), math.nan]
        return None

    g.set_projection(project)
    walk(g, 20, seed=1)
    r = g.last_refit
    poisoned = sum(1 for s in calls if 0.12 < s[0] <= 0.13)
    moved = sum(1 for s in calls if s[0] > 0.13)
    # A poisoned state was changed too (its y), so it counts as projected as well as refused.
    assert r.checked == len(calls) and (r.projected, r.refused) == (moved + poisoned, poisoned)
    assert moved > 0 and poisoned > 0 and r.starts == 20
    starts = g.starts
    assert np.isfinite(starts).all() and (starts[:, 0] <= np.float32(0.13)).all()
    assert ((starts[:, 0] <= 0.12) | (starts[:, 0] == np.float32(0.13))).all()
    assert (g.stats.projected, g.stats.refused) == (r.projected, r.refused)
    # A projection runs before the validity check, which sees the projected state.
    seen = []
    g.set_validity(lambda s: seen.append(s.copy()) or True)
    walk(g, 20, seed=2)
    assert seen and all(s[0] <= np.float32(0.13) and np.isfinite(s).all() for s in seen)


@pytest.mark.parametrize(
    "bad, cause",
    [
        (lambda s: [0.5], ValueError),  # wrong length
        (lambda s: np.zeros((2, 2), np.float32), ValueError),  # not 1-D
        (lambda s: "no", (TypeError, ValueError)),  # not numbers
        (lambda s: s.astype(np.complex64), TypeError),  # not real numbers
    ],
)
def test_a_projection_that_raises_or_returns_garbage_fails_the_refit_cleanly(bad, cause):
    g = gene.Generator(2, period=10, seed=0)
    walk(g, 10, seed=0)
    before = g.starts
    g.set_projection(bad)
    with pytest.raises(gene.ProjectionCallbackError) as info:
        walk(g, 10, seed=1)
    assert isinstance(info.value.__cause__, cause)
    assert (g.stats.episodes, g.stats.refits) == (20, 1)
    np.testing.assert_array_equal(g.starts, before)
    with pytest.raises(TypeError):
        g.set_projection(3)  # type: ignore[arg-type]
    # The next period retries with a working one.
    g.set_projection(lambda s: None)
    walk(g, 10, seed=2)
    assert g.stats.refits == 2 and g.last_refit.projected == 0


def test_a_reentrant_call_from_the_callback_is_refused_and_changes_nothing():
    g = gene.Generator(2, period=10, seed=0)
    errors = []

    def valid(state):
        for call in (
            lambda: g.observe(state),
            lambda: g.end_episode(True),
            lambda: g.next_start(),
            lambda: g.stats,
            lambda: g.set_validity(lambda s: True),
        ):
            try:
                call()
            except gene.ReentrantCallError as e:
                errors.append(e)
        return True

    g.set_validity(valid)
    walk(g, 10, seed=0)
    assert len(errors) == 5 * g.last_refit.checked
    reference = gene.Generator(2, period=10, seed=0)
    reference.set_validity(lambda s: True)
    walk(reference, 10, seed=0)
    np.testing.assert_array_equal(g.starts, reference.starts)
    assert g.stats == reference.stats


def test_the_gil_is_released_during_a_refit():
    # A refit long enough to be seen from another thread: many epochs over many states.
    g = gene.Generator(4, period=1, vae_epochs=100, seed=0)
    rng = np.random.default_rng(0)
    for s in rng.random((2000, 4)):
        g.observe(s)
    started = threading.Event()
    done: list[BaseException | None] = []

    def refit():
        started.set()
        try:
            g.end_episode(False)
            done.append(None)
        except BaseException as e:  # reported below
            done.append(e)

    t = threading.Thread(target=refit)
    t.start()
    started.wait()
    busy = 0
    while t.is_alive():
        # Python runs here while the other thread is inside the refit only if the refit
        # released the GIL; the generator itself is busy meanwhile.
        try:
            g.stats
        except gene.ReentrantCallError:
            busy += 1
    t.join()
    assert done == [None]
    assert busy > 0
    assert g.stats.refits == 1


def test_a_validity_callable_that_refers_to_its_generator_is_collected():
    import gc
    import weakref

    def make() -> weakref.ref:
        g = gene.Generator(2, period=5)

        def valid(state):  # refers to g: a cycle g -> valid -> g
            return g.state_dim == 2

        g.set_validity(valid)
        walk(g, 5, seed=0)
        assert g.stats.checked > 0
        return weakref.ref(valid)

    ref = make()
    gc.collect()
    assert ref() is None


def test_ctrl_c_stops_a_long_refit_and_the_generator_stays_usable():
    # 1,000 epochs over 10,000 states: a refit of tens of seconds, stopped after 0.2 s.
    g = gene.Generator(2, period=10, vae_epochs=1000, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(9):
        for s in rng.random((1000, 2), dtype=np.float32):
            g.observe(s)
        g.end_episode(False)
    for s in rng.random((1000, 2), dtype=np.float32):
        g.observe(s)
    # Python's own Ctrl-C handler for the test's length: a process started with SIGINT ignored
    # (a background job of a non-interactive shell, nohup) inherits no KeyboardInterrupt
    # handler, and `interrupt_main` then does nothing.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.2, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            g.end_episode(False)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    # The 10th episode was recorded and its refit stopped: no refit, no starts, 10,000
    # states still buffered for the next period's retry.
    stats = g.stats
    assert (stats.episodes, stats.refits, stats.starts) == (10, 0, 0)
    assert stats.failed_buffered == 10_000 and g.last_refit is None
    # Still usable.
    g.observe(np.zeros(2, np.float32))
    assert g.next_start() is None
