"""The FDIR detector's settings (:class:`FdirConfig`) and the names its options take: plain
Python, so that the command line builds its options (``vimu fdir --help``) without loading the
detector and scipy. :mod:`vimu.fusion.fdir` runs them."""

from __future__ import annotations

from dataclasses import dataclass

from vimu.core.errors import VimuError

# bias: window mean; chi2: window χ²; both: bias + chi2; variance: bias + per-channel variance
TESTS = ("bias", "chi2", "both", "variance")
#: Whitening of :func:`vimu.fusion.fdir.fdir_fusion`: the fusion's residual σ or Kalibr's densities.
NOISE_SOURCES = ("residual", "calibration")


@dataclass(frozen=True)
class FdirConfig:
    """Detector settings.

    far_per_hour: target false alarms per hour (upcrossings of the threshold, fault-free).
    window_s: the statistic's sliding window. baseline_s: trailing parity mean removed (slow biases);
    min_baseline_s: no decision before this much baseline exists.
    persistence: (k, n), latch when k of the last n epochs exceed the threshold.
    clear_s: clear a fault once the full array stays consistent this long (None: faults stay latched).
    noise_inflation: factor on the whitening σ (a robust margin for unmodelled, correlated errors).
    pd: detection probability the minimum detectable bias is quoted at.
    adaptive: scale T down by the baseline's parity variance where it exceeds the model's (vibration).
    tests: ``chi2`` (Σ|p|² over the window, χ²(window·dof)), ``bias`` (|Σp|²/window, the bias GLR,
    χ²(dof): vibration averages out), ``both`` (the false-alarm rate split between them) or
    ``variance`` (bias + the largest per-channel window variance along that channel's signature:
    zero-mean faults such as noise bursts; the rate split between them).
    robust: divide T by the record's robust dispersion factor (:func:`dispersion_factor`, ≥ 1).
    require_confirmation: an alarm no single IMU's removal explains (leave-one-out clears for none:
    a shock, a common-mode inconsistency) is reported as rejected, not latched.
    residual_margin: factor on the fusion's residual σ estimate when :func:`fdir_fusion` whitens with
    it (recorded data: the per-sample residual σ says nothing of the heavy, motion-correlated tails
    of the window mean that vibration and five asynchronous clocks leave; docs/fdir.md measures it).
    """

    far_per_hour: float = 1.0
    window_s: float = 0.1
    baseline_s: float = 10.0
    min_baseline_s: float = 1.0
    persistence: tuple[int, int] = (15, 20)
    clear_s: float | None = None
    noise_inflation: float = 1.0
    pd: float = 0.99
    adaptive: bool = True
    robust: bool = False
    tests: str = "bias"
    require_confirmation: bool = True
    residual_margin: float = 4.0

    def __post_init__(self) -> None:
        k, n = self.persistence
        checks = (
            (self.far_per_hour > 0, "far_per_hour", "must be > 0"),
            (self.window_s > 0, "window_s", "must be > 0"),
            (self.baseline_s >= self.min_baseline_s > 0, "baseline_s", "must be >= min_baseline_s > 0"),
            (1 <= k <= n, "persistence", "needs 1 <= k <= n"),
            (self.clear_s is None or self.clear_s > 0, "clear_s", "must be > 0"),
            (self.noise_inflation > 0, "noise_inflation", "must be > 0"),
            (self.residual_margin > 0, "residual_margin", "must be > 0"),
            (0 < self.pd < 1, "pd", "must be in (0, 1)"),
            (self.tests in TESTS, "tests", "must be one of " + ", ".join(TESTS)),
        )
        for ok, name, what in checks:
            if not ok:
                raise VimuError(what, source="fdir", field=name)
