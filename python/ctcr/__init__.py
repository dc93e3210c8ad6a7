"""ctcr: rotational home calibration of concentric tube continuum robots.

numpy arrays in, numpy arrays and plain dicts out, over the same Rust code
as the ``ctcr`` command line:

- :func:`calibrate` — one recording (joint and signal streams) to a home,
- :class:`Robot` / :func:`paper_robot` — the Cosserat model, ``fk`` for one
  configuration or N at once (parallel, without the GIL), ``backbone``,
- :func:`stats` / :func:`f_test` — the paper's reproducibility statistics,
- :func:`simulate_recording` — synthetic recordings with their truth,
- :func:`read_session` — a session folder written by ``ctcr run``.

Bad input raises ``ValueError`` and data that allows no calibration
:class:`CalibrationError`, with the CLI's one-line messages.
"""

from ._ctcr import (
    PAPER_MAGNET_MM,
    Calibration,
    CalibrationError,
    Robot,
    __version__,
    calibrate,
    f_test,
    input_address,
    paper_robot,
    read_session,
    simulate_recording,
    stats,
)

__all__ = [
    "PAPER_MAGNET_MM",
    "Calibration",
    "CalibrationError",
    "Robot",
    "__version__",
    "calibrate",
    "f_test",
    "input_address",
    "paper_robot",
    "read_session",
    "simulate_recording",
    "stats",
]
