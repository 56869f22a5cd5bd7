"""Type stubs of gene's compiled module (gene-py/src/lib.rs); import from ``gene``."""

from typing import Callable, Literal, Self, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "GeneError",
    "Generator",
    "InternalError",
    "MAX_STATE_DIM",
    "NoModelError",
    "ProjectionCallbackError",
    "ReentrantCallError",
    "RefitReport",
    "Stats",
    "TooManyRejectionsError",
    "TrainingDivergedError",
    "TrainingFailedError",
    "ValidityCallbackError",
    "_host_defaults",
]

MAX_STATE_DIM: int
"""Largest number of state components a Generator handles (64)."""

def _host_defaults(state_dim: int) -> dict[str, int | float | str]:
    """gene-host's default settings as Generator's keyword arguments (for the tests)."""

class GeneError(Exception):
    """Base class of gene's errors (bad arguments raise ValueError or TypeError instead)."""

class TrainingFailedError(GeneError):
    """VAE training failed during a refit; the episode was recorded, the previous starts are
    kept and the next period retries."""

class TrainingDivergedError(TrainingFailedError):
    """VAE training diverged (non-finite loss or weights; typically a learning rate too large
    for the data). The episode was recorded, the previous starts are kept and the next period
    retries."""

class TooManyRejectionsError(GeneError):
    """Rejection sampling ran out of its draw budget during a refit; the episode was recorded,
    the previous starts are kept and the next period retries."""

class NoModelError(GeneError):
    """No model yet: no refit has completed."""

class ReentrantCallError(GeneError):
    """A call on a Generator made while another call on it runs (from its validity callable,
    or from another thread during a refit); nothing was done."""

class ValidityCallbackError(GeneError):
    """The validity callable raised an Exception (it is ``__cause__``). The refit failed as a
    training failure does: the episode was recorded, the previous starts are kept and the next
    period retries. (A KeyboardInterrupt or other BaseException propagates as it is.)"""

class ProjectionCallbackError(GeneError):
    """The projection callable raised an Exception (it is ``__cause__``) or returned something
    that is neither None nor a state of ``state_dim`` numbers. The refit failed as a training
    failure does: the episode was recorded, the previous starts are kept and the next period
    retries. (A KeyboardInterrupt or other BaseException propagates as it is.)"""

class InternalError(GeneError):
    """A bug in gene (a Rust panic was caught). The Generator is unusable after it."""

@final
class Stats:
    """Counters of a Generator over its whole life (a snapshot). Picklable and copyable; the
    constructor takes every attribute in order (as ``repr`` shows), for unpickling."""

    def __new__(
        cls,
        episodes: int,
        refits: int,
        refused: int,
        checked: int,
        refusal_rate: float,
        projected: int,
        failed_buffered: int,
        successful_buffered: int,
        starts: int,
    ) -> Self: ...

    @property
    def episodes(self) -> int:
        """Episodes ended."""
    @property
    def refits(self) -> int:
        """Refits completed."""
    @property
    def refused(self) -> int:
        """Decoded states the validity callable refused (or the projection left non-finite),
        over all refits."""
    @property
    def checked(self) -> int:
        """Decoded states checked by the validity or projection callable (refused included)."""
    @property
    def refusal_rate(self) -> float:
        """``refused / checked`` (0 when nothing was checked)."""
    @property
    def projected(self) -> int:
        """Decoded states the projection callable changed, over all refits."""
    @property
    def failed_buffered(self) -> int:
        """States in B0 (failed episodes) now."""
    @property
    def successful_buffered(self) -> int:
        """States in B1 (successful episodes) now."""
    @property
    def starts(self) -> int:
        """Start states of the current period (what ``next_start`` cycles through)."""

@final
class RefitReport:
    """What one refit saw and did (a snapshot). Picklable and copyable; the constructor takes
    every attribute in order (as ``repr`` shows), for unpickling."""

    def __new__(
        cls,
        refit: int,
        episode: int,
        failed: int,
        successful: int,
        reconstruction_mse: float,
        spread_in_bandwidths: float,
        tries: int,
        refused: int,
        checked: int,
        projected: int,
        replaced_by_nearest: int,
        starts: int,
        train_seconds: float,
        total_seconds: float,
    ) -> Self: ...

    @property
    def refit(self) -> int:
        """1 for the first refit."""
    @property
    def episode(self) -> int:
        """Episodes ended when it ran."""
    @property
    def failed(self) -> int:
        """|B0|, states of failed episodes trained on."""
    @property
    def successful(self) -> int:
        """|B1|, states of successful episodes trained on."""
    @property
    def reconstruction_mse(self) -> float:
        """VAE reconstruction error on the training states (normalised units)."""
    @property
    def spread_in_bandwidths(self) -> float:
        """Largest per-axis extent of the encodings, in bandwidths (near 1: posterior collapse)."""
    @property
    def tries(self) -> int:
        """Rejection-sampling draws."""
    @property
    def refused(self) -> int:
        """Decoded states the validity callable refused (or the projection left non-finite)."""
    @property
    def checked(self) -> int:
        """Decoded states checked (refused included)."""
    @property
    def projected(self) -> int:
        """Decoded states the projection callable changed."""
    @property
    def replaced_by_nearest(self) -> int:
        """Refused states finally replaced by nearest buffered states."""
    @property
    def starts(self) -> int:
        """Start states generated (``period``, fewer only if even buffered states were refused)."""
    @property
    def train_seconds(self) -> float:
        """Wall time of VAE training, in seconds (measured only)."""
    @property
    def total_seconds(self) -> float:
        """Wall time of the whole refit, in seconds (measured only)."""

@final
class Generator:
    """GENE's online start-state generator (paper Algorithm 1).

    During an episode call ``observe(state)`` with each state; at its end
    ``end_episode(success)``. Every ``period`` episodes it trains a VAE on the states seen and
    generates ``period`` start states; ``next_start()`` gives one with probability ``p``, else
    None. The same seed and the same calls give the same starts. Not for concurrent use: a call
    made while another runs raises ReentrantCallError.
    """

    def __new__(
        cls,
        state_dim: int,
        period: int = 200,
        p: float = 0.8,
        latent_dim: int = 1,
        seed: int = 0,
        *,
        mode: Literal["gene", "gene-e"] = "gene",
        output: Literal["decoded", "nearest-buffered"] = "decoded",
        bandwidth: float = 0.05,
        epsilon: float = 0.1,
        candidates: int = 0,
        buffer_capacity: int = 20000,
        max_tries_per_state: int = 1000,
        replacement_rounds: int = 10,
        vae_learning_rate: float = 1e-3,
        vae_epochs: int = 3,
        vae_batch_size: int = 16,
        vae_kl_weight: float = 1e-3,
    ) -> Self:
        """A generator for states of ``state_dim`` components (1..=64).

        Args:
            state_dim: components of a state (the environment's generator slice), 1..=64.
            period: ``T``, episodes between refits and starts generated per refit, 1..=100000.
            p: probability that ``next_start`` gives a generated state, in [0, 1].
            latent_dim: ``k``, dimension of the VAE's encodings, 1..=8.
            seed: seed of all randomness (buffers, VAE training, generation, the ``p`` coin),
                0..=2**64 - 1.
            mode: ``"gene"`` (keep ``|f0 - f1|`` low, the paper's method) or ``"gene-e"``
                (keep ``f0`` low, the ablation).
            output: ``"decoded"`` (the decoder's states, the paper) or ``"nearest-buffered"``
                (the buffered real state nearest each accepted encoding).
            bandwidth: KDE bandwidth ``h`` in encoding units, in [1e-6, 1e3].
            epsilon: rejection-sampling envelope slack, ``M = (1 + epsilon) * max f``, in
                [0, 1e9].
            candidates: candidate encodings per refit, 0..=1000000 (0 means ``10 * period``).
            buffer_capacity: states held per buffer (B0 and B1 each), 1..=1000000; past it a
                uniform sample.
            max_tries_per_state: rejection-sampling draws per generated state, 1..=100000, and
                ``period * max_tries_per_state`` at most 1e8.
            replacement_rounds: rounds of fresh draws replacing refused states before falling
                back to the nearest buffered states, 0..=100.
            vae_learning_rate: Adam learning rate of the VAE, in (0, 1].
            vae_epochs: passes over the buffered states per refit, 1..=1000.
            vae_batch_size: states per Adam step, 1..=65536.
            vae_kl_weight: weight of the VAE's KL term, in [0, 1e3].

        Raises:
            ValueError: a setting out of its range.
            TypeError: a setting of the wrong type (a float or a bool for an int setting, a
                bool for a float setting).
        """
    @property
    def state_dim(self) -> int:
        """Components of a state."""
    @property
    def config(self) -> dict[str, int | float | str]:
        """The settings, as a dict of the constructor's keyword arguments."""
    def observe(self, state: npt.ArrayLike) -> None:
        """Record one state of the current episode: ``state_dim`` finite numbers (a float32
        C-contiguous array is read without a copy).

        Raises:
            ValueError: another length or shape, or NaN/inf (nothing is recorded).
            TypeError: an array of complex numbers, datetimes, timedeltas or records
                (nothing is recorded).
            ReentrantCallError: called from the validity callable.
        """
    def end_episode(self, success: bool) -> None:
        """End the current episode; ``success`` when it reached the goal. Every
        ``period``-th episode this refits, with the GIL released (the other calls keep it).

        Raises:
            TrainingFailedError, TrainingDivergedError, TooManyRejectionsError,
            ValidityCallbackError, ProjectionCallbackError: the refit failed (the episode was
                recorded; the previous starts are kept; the next period retries).
            KeyboardInterrupt: Ctrl-C during the refit (VAE training, encoding, scoring),
                which stops within about 20 ms (any Python signal handler that raises stops it
                the same way, with its exception), with the same guarantees. Only the KDE fit
                and rejection sampling run to their end first.
            ReentrantCallError: called from the validity callable.
        """
    def next_start(self) -> npt.NDArray[np.float32] | None:
        """With probability ``p`` (once a refit produced starts) the next generated start
        state, a new float32 array of ``state_dim`` values; else None (start from the
        environment's own initial state)."""
    def set_validity(self, valid: Callable[[npt.NDArray[np.float32]], bool]) -> None:
        """Check every start state with ``valid(state) -> bool``; refused states are replaced,
        refused decoded states counted (refused buffered ones, the nearest-buffered output's
        and fallback's, are the environment's own and are not). It runs inside ``end_episode``; calls it makes on this generator
        raise ReentrantCallError; if it raises, ``end_episode`` raises ValidityCallbackError
        from it (a KeyboardInterrupt propagates as it is).

        Raises:
            TypeError: ``valid`` is not callable.
        """
    def set_projection(
        self,
        project: Callable[[npt.NDArray[np.float32]], npt.ArrayLike | None],
    ) -> None:
        """Move every decoded start state into the environment's valid set before the validity
        check: ``project(state)`` gets a new float32 array of ``state_dim`` values and returns
        the projected state (``state_dim`` numbers; it may modify and return its argument) or
        None to keep it. States it changed are counted (``RefitReport.projected``,
        ``stats.projected``); one it leaves with NaN or inf is refused and replaced, never
        handed out. With a projection every decoded state is counted in ``checked``. It runs
        inside ``end_episode``; calls it makes on this generator raise ReentrantCallError; if
        it raises or returns anything else, ``end_episode`` raises ProjectionCallbackError from
        it (a KeyboardInterrupt propagates as it is).

        Raises:
            TypeError: ``project`` is not callable.
        """
    def save_model(self) -> bytes:
        """The model of the last refit (gene-core's versioned blob), for gene's C sampler API.

        Raises:
            NoModelError: before the first refit.
        """
    @property
    def starts(self) -> npt.NDArray[np.float32]:
        """The start states of the current period, shape ``(n, state_dim)``."""
    @property
    def stats(self) -> Stats:
        """Counters over the generator's whole life."""
    @property
    def last_refit(self) -> RefitReport | None:
        """What the last refit saw and did; None before the first refit."""
