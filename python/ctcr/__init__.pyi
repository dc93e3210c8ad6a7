"""Type stubs of ctcr (the native module ctcr._ctcr, re-exported)."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

PAPER_MAGNET_MM: Tuple[float, float, float]
"""The paper's ring magnet (outer diameter, inner diameter, height in mm):
the defaults of calibrate's magnet_od_mm, magnet_id_mm and magnet_height_mm."""

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]

class CalibrationError(Exception):
    """The data was read but allows no calibration (the CLI's exit status 1)."""

    diagnostics: Dict[str, Any]
    """What the pipeline found before it stopped (as `ctcr calibrate --json`'s
    `diagnostics` on failure)."""
    warnings: List[str]
    """Repairs and remarks found before the stop."""

class Calibration:
    """The home of one tube from one recording."""

    @property
    def sensor(self) -> str:
        """Sensor kind: 'inductive', 'hall' or 'em'."""
    @property
    def alpha_c_deg(self) -> float:
        """Home alpha_c = (alpha_cl + alpha_cr) / 2, a joint reading (deg)."""
    @property
    def alpha_c_std_err_deg(self) -> float:
        """Standard error of alpha_c from both pass fits (deg)."""
    @property
    def alpha_cl_deg(self) -> float:
        """Extremum of the first pass in time (deg)."""
    @property
    def alpha_cr_deg(self) -> float:
        """Extremum of the second pass (deg)."""
    @property
    def half_hysteresis_deg(self) -> float:
        """(alpha_cl - alpha_cr) / 2: backlash plus latency per direction (deg)."""
    @property
    def segments_s(self) -> Tuple[float, float, float, float]:
        """The four segment boundaries t_C in the input clock (s)."""
    @property
    def signal_delay_s(self) -> float:
        """Sensor-clock shift applied (s)."""
    @property
    def passes(self) -> List[Dict[str, Any]]:
        """Both pass fits: alpha_extremum_deg, std_err_deg, window_s, params,
        fit, and the samples used as arrays alpha_deg and value."""
    @property
    def diagnostics(self) -> Dict[str, Any]:
        """segmentation, rest_noise, saturation, motion, synced_samples."""
    @property
    def warnings(self) -> List[str]:
        """Repairs of the input and remarks on it, in the order found."""
    @property
    def compute_time_s(self) -> float:
        """Wall time of the Rust pipeline alone (s)."""
    def to_dict(self) -> Dict[str, Any]:
        """The result as `ctcr calibrate --json` writes it."""

def calibrate(
    joint_time_s: ArrayLike,
    joint_alpha_deg: ArrayLike,
    signal_time_s: ArrayLike,
    signal: ArrayLike,
    sensor: str = "inductive",
    *,
    signal_delay_s: float = 0.0,
    time_unit: str = "s",
    magnet_od_mm: float = ...,
    magnet_id_mm: float = ...,
    magnet_height_mm: float = ...,
    hall_background_mt: Optional[ArrayLike] = None,
) -> Calibration:
    """Calibrates one tube from its joint and signal streams (S-8..S-10).

    Both streams share one clock; times must increase strictly and every
    number be finite. `signal` is 1-D (inductive value, Hall magnitude, EM y)
    or N x 3 (Hall bx,by,bz; EM x,y,z). The keyword arguments are the options
    of `ctcr calibrate` (`time_unit`: 's', 'ms', 'us' or 'ns' for both time
    arrays; the magnet defaults to PAPER_MAGNET_MM). Raises ValueError for unusable input and CalibrationError when
    the data allows no calibration.
    """

class Robot:
    """A concentric tube robot (tubes innermost first) and its Cosserat model."""

    @staticmethod
    def from_toml(path_or_text: Union[str, "os.PathLike[str]"]) -> "Robot":
        """From a robot.toml path, or its text (a str with a newline or '=')."""
    @property
    def name(self) -> str: ...
    @property
    def n_tubes(self) -> int: ...
    @property
    def tubes(self) -> List[Dict[str, float]]:
        """od_mm, id_mm, straight_mm, curved_mm, kappa_per_m, youngs_gpa, poisson."""
    def fk(
        self, alpha_deg: ArrayLike, beta_mm: ArrayLike, *, tolerance_mm: Optional[float] = None
    ) -> Dict[str, Any]:
        """Forward kinematics of one configuration (n values each: tip_mm,
        tangent, frame, converged, uz0_per_m, iterations, residual_per_m,
        min_singular_value; error when unconverged) or of N (N x n arrays:
        tip_mm and tangent N x 3, converged N, error N strings), solved in
        parallel without the GIL. tolerance_mm: the tip integration tolerance
        (`ctcr fk --tolerance-mm`; default the model's, 1e-4 mm)."""
    def backbone(
        self,
        alpha_deg: ArrayLike,
        beta_mm: ArrayLike,
        step_mm: float = 1.0,
        *,
        tolerance_mm: Optional[float] = None,
    ) -> Dict[str, FloatArray]:
        """s_mm, x_mm, y_mm, z_mm every step_mm from the base plate to the tip;
        RuntimeError when the configuration does not solve."""
    def __len__(self) -> int: ...

def paper_robot() -> Robot:
    """The reference paper's three-tube robot."""

def stats(
    series: Sequence[Any],
    tube: Sequence[Any],
    alpha_c_deg: ArrayLike,
    confidence: float = 0.95,
) -> Dict[str, List[Any]]:
    """sigma (eq. 9) and its chi-square interval (eq. 10) per series and tube,
    as columns: series, tube, n, mean_deg, sigma_deg, ci_low_deg, ci_high_deg,
    note. `pandas.DataFrame(stats(...))` is the table."""

def f_test(
    series: Sequence[Any],
    tube: Sequence[Any],
    alpha_c_deg: ArrayLike,
    alternative: str = "two-sided",
) -> Dict[str, List[Any]]:
    """F-tests of equal variances per tube and ordered pair of series, as
    columns tube, series_a, series_b, f, p (`ctcr stats`'s p-value matrices
    in long form; `alternative`: 'two-sided', 'greater' or 'less')."""

def simulate_recording(
    sensor: str,
    seed: int = 1,
    *,
    home_deg: Optional[float] = None,
    backlash_deg: Optional[float] = None,
    latency_s: Optional[float] = None,
    radius_mm: Optional[float] = None,
    gap_mm: Optional[float] = None,
    half_range_deg: Optional[float] = None,
    noise: Optional[float] = None,
    sensor_period_s: Optional[float] = None,
    clip: Optional[ArrayLike] = None,
    speed_deg_s: Optional[float] = None,
    rest_s: Optional[float] = None,
    hall_background_mt: Optional[ArrayLike] = None,
    hall_dipole: bool = False,
) -> Dict[str, Any]:
    """A simulated S-7 recording (as `ctcr simulate-recording`): joint_time_s,
    joint_alpha_deg, signal_time_s, signal (1-D or N x 3), signal_columns and
    truth (alpha_true_deg, ...)."""

def read_session(path: Union[str, "os.PathLike[str]"]) -> Dict[str, Any]:
    """A session folder of `ctcr run`: path, info (session.toml), result
    (result.json or None) and recordings (per folder: tube, round, folder,
    path, complete, joint_time_s, joint_alpha_deg, signal_time_s, signal,
    signal_axes, warnings)."""

def input_address(a: ArrayLike) -> int:
    """Where the ctcr functions read a's numbers: a.ctypes.data for a
    C-contiguous float64 array (read in place), a copy's address otherwise."""
