"""gene: Generative Exploration and Exploitation (Jiang & Lu, AAAI 2020) for Python.

GENE is a start-state curriculum for sparse-reward reinforcement learning: it watches the
states of failed and successful episodes, and every ``period`` episodes trains a VAE on them
and generates start states where the two kinds of episode differ (the frontier of what the
agent can already do). The work is done in Rust (gene-host's online loop, gene-core's
inference), the same code gene's C ABI runs.

- :class:`Generator`: the online generator (``observe``, ``end_episode``, ``next_start``,
  ``set_validity``, ``set_projection``, ``save_model``, ``stats``, ``last_refit``).
- :mod:`gene.gymnasium`: ``GeneStartWrapper``, a ``gymnasium.Wrapper`` that starts episodes
  from generated states (needs ``gymnasium``).

Errors: ``ValueError`` (or ``TypeError``) for bad arguments; :class:`GeneError` and its
subclasses for the rest.
"""

from ._gene import (
    MAX_STATE_DIM,
    GeneError,
    Generator,
    InternalError,
    NoModelError,
    ProjectionCallbackError,
    ReentrantCallError,
    RefitReport,
    Stats,
    TooManyRejectionsError,
    TrainingDivergedError,
    TrainingFailedError,
    ValidityCallbackError,
)

__all__ = [
    "MAX_STATE_DIM",
    "GeneError",
    "Generator",
    "InternalError",
    "NoModelError",
    "ProjectionCallbackError",
    "ReentrantCallError",
    "RefitReport",
    "Stats",
    "TooManyRejectionsError",
    "TrainingDivergedError",
    "TrainingFailedError",
    "ValidityCallbackError",
]
