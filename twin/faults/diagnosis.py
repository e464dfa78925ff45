"""Fault diagnosis (paper Fig. 1, "compares the PID output with the sensor data"): residuals at the PID
rate, change detection, isolation of the wheel and the kind.

Residuals, one set per PID-period sample (columns of `twin.runlog.RESIDUAL_COLUMNS`):

    r{i}_pid     PID output − measured wheel speed [rad/s]
    r{i}_model   measured wheel speed − the identified motor K/(τs+1) (paper §3.1.2: K = 1, τ = 0.05 s)
                 driven by the PID output [rad/s]; the model's mean over each PID period is exact for a
                 set point held over it, so on a healthy wheel only torque saturation leaves a residual
    r_yaw        gyro yaw rate − the yaw rate the encoders give, r/(3L) Σ measured [rad/s] (gyro averaged
                 over the period by the trapezoid rule, like the encoders' mean)
    r{vx,vy,omega}_twist  commanded twist − J⁻¹ r · measured [m/s, m/s, rad/s]
    worn{i}_est  radius loss of wheel i estimated by the yaw regression [-]
    gyro_bias_est  gyro bias estimated by the yaw regression [rad/s]
    noise{i}_stat  RMS of r{i}_model's sample-to-sample change over the last second [rad/s]

Change detection and isolation:

- *Fast wheel test*: |r{i}_model| > ``speed_threshold`` on ``confirm`` consecutive samples (a motor at
  its torque limit whose wheel turns is not counted: a healthy motor saturating lags its unlimited model;
  a motor that gives no torque while its set point and speed differ by more than `FREE_PID` is counted:
  a free wheel keeps rolling near its old speed at first; so is a wheel measured still while its PID
  asks for more than `ASKED`) is a candidate fault of wheel i (onset: the
  start of the first period over the threshold). Its kind, from the last ``confirm`` samples: with motor
  torque readings, each motor fault has its torque signature: ``free`` none (< `NO_TORQUE`); ``locked``
  the wheel stands still with the motor stalled (>= `STALL` × min(limit, kv·gear·|set point|));
  ``encoder_stuck`` the encoder stands still while the motor turns freely (far below that stall torque);
  ``weak`` a lag at one torque ceiling below `PLATEAU` × the limit. Else the yaw residual's ratio to what
  a lying encoder would cause, ``ρ = r_yaw / e`` with ``e = −r/(3L) · r{i}_model``, ≈ 1 on every sample
  (in `RHO_SENSOR`): the encoder lies (``encoder_stuck`` if still, else ``encoder_noise``; ρ ≈ 0, or ≫ 1
  while a brake jerks the robot, when the wheel itself misbehaves). A lag with torque readings that fit
  no motor fault is the floor's doing (slip): no detection, the window slides on. Without torque
  readings (the kinematic plant): ``locked`` if the wheel stands still, else ``free``.
- *Torque ceiling* (weak motors): ``confirm`` samples, not necessarily consecutive, where the wheel lags
  its model by more than `LAG` and the motor's |torque| is the same value (within `FLAT`, relative: a
  limit clips it exactly) below `PLATEAU` × the rated limit: ``weak``, value ceiling / rated limit. A weak
  motor differs from a healthy one only when the path asks for more torque than it has left; on the
  lemniscate that is a single PID sample after some MPC command steps (a 0.25 m/s Δu), so the test
  collects them over the run instead of asking for consecutive ones.
- *Yaw regression* (worn wheels, gyro bias): a bank of recursive least-squares fits, forgetting time
  ``yaw_window``, of ``r_yaw dt``: a null hypothesis ``b dt`` (a gyro bias b) and one per wheel,
  ``c_i · measured_i dt + b dt``. A wheel worn by a fraction f rolls on (1 − f) r, so the gyro sees its
  contribution short by f r/(3L) · measured_i: c_i = −f r/(3L), hence ``worn{i}_est = −3L c_i / r``.
  One regression on all three wheels at once cannot isolate: with the heading along the path (local
  vy ≈ 0, the lemniscate) measured_2 = (measured_1 + measured_3) / 2, so a worn wheel 2 and wheels 1 and 3
  each worn by half give the same yaw residual. Under the single-fault assumption the bank separates them:
  wheel i is worn when its estimate is over ``worn_threshold``, its fit's error (exponentially weighted
  over `FIT_WINDOW`) is the lowest of the three and below `FIT_RATIO` × the null's, for ``hold`` seconds.
  A gyro bias is the null's b over ``bias_threshold`` while no wheel fit beats the null by `BIAS_RATIO`,
  for ``hold`` seconds. Samples where a wheel lags its
  model by more than `SLIP_GATE` (saturation, slip) are left out of the fits.
- *Noise test*: ``noise{i}_stat`` over ``noise_threshold`` with the window's mean residual near zero
  (`NOISE_MEAN`), for ``hold`` seconds: ``encoder_noise``, value σ ≈ statistic / √2.

The slow tests pause for `SETTLE` seconds after the fast test confirms a fault.

``ir_dead`` is not diagnosed: in an empty world healthy IR sensors read their maximum range too.
A ``weak`` motor differs from a healthy one only while it saturates (the issue's steady-state table);
see the README's fault section for the measured evidence.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin import kinematics
from twin.control.pid import lagged_ramp, ramp_step
from twin.params import ROBOTINO4, RobotParams
from twin.runlog import RESIDUAL_COLUMNS
from twin.types import MotorModel

_PID_COLS = ("r1_pid", "r2_pid", "r3_pid")
_MODEL_COLS = ("r1_model", "r2_model", "r3_model")
_NOISE_COLS = ("noise1_stat", "noise2_stat", "noise3_stat")
_WORN_COLS = ("worn1_est", "worn2_est", "worn3_est")


@dataclass(frozen=True)
class Detection:
    """A confirmed fault.

    Attributes:
        kind: The fault kind (`twin.faults.kinds.FAULT_KINDS`).
        wheel: Wheel 1..3, or None.
        t: When it was confirmed in [s].
        t_onset: The estimated onset in [s].
        value: The estimated value (weak factor, worn fraction, σ, bias) or None.
        evidence: One line on what decided it.
    """

    kind: str
    wheel: int | None
    t: float
    t_onset: float
    value: float | None = None
    evidence: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "wheel": self.wheel,
            "t": self.t,
            "t_onset": self.t_onset,
            "value": self.value,
            "evidence": self.evidence,
        }


@dataclass(frozen=True)
class Thresholds:
    """The monitor's settings (see `twin.experiments.config.DiagnosisConfig` for units)."""

    speed_threshold: float
    confirm: int
    yaw_window: float
    worn_threshold: float
    bias_threshold: float
    noise_threshold: float
    hold: float

    @classmethod
    def of(cls, cfg: Any = None) -> Thresholds:
        """From a `DiagnosisConfig` (None: the calibrated defaults of `twin.faults.thresholds`)."""
        from twin.faults import thresholds as th

        if cfg is None:
            return cls(
                th.SPEED_THRESHOLD,
                th.CONFIRM,
                th.YAW_WINDOW,
                th.WORN_THRESHOLD,
                th.BIAS_THRESHOLD,
                th.NOISE_THRESHOLD,
                th.HOLD,
            )
        return cls(
            cfg.speed_threshold,
            cfg.confirm,
            cfg.yaw_window,
            cfg.worn_threshold,
            cfg.bias_threshold,
            cfg.noise_threshold,
            cfg.hold,
        )


RHO_SENSOR = (0.5, 2.0)
"""Range of the yaw-residual ratio ρ (every sample of the confirm window) that puts the fault on the
encoder: ≈ 1 when it lies; ≈ 0 or, while a brake jerks the robot (|r_yaw| up to 4 rad/s), ≫ 1 otherwise."""
STALL = 0.95
"""A still wheel whose motor gives at least this fraction of its torque limit is locked (stalled)."""
STILL = 0.1
"""[rad/s] a wheel measured below this over the confirm window stands still (or its encoder does)."""
NO_TORQUE = 1e-6
"""[N m] a motor below this on every sample of the confirm window gives no torque. The twin's free
motor reads exactly 0; a healthy one crossed 1e-4 N m on two samples in 60 min of fault-free runs (the
slow wheel 2 reversing). A real current sensor needs this above its noise."""
PLATEAU = 0.9
"""A motor lagging its model at a torque below this fraction of the nominal limit is weak."""
LAG = 0.1
"""[rad/s] wheel-model residual that counts as "lagging its model" for the weak test."""
ASKED = 0.3
"""[rad/s] a wheel measured still (< `STILL`) while its model (the PID's output through the motor
controller's ramp and lag) turns it faster than this is a candidate too: a wheel turning slower than
``speed_threshold`` cannot show a lock or a stuck encoder in its residual (the lemniscate's rear wheel 2
turns at 0.3-1.1 rad/s), but its PID winds up against it. Against the PID's output itself a healthy
wheel reversing behind the ramp read still for two 10 ms samples (`examples/fast.toml`)."""
FREE_PID = 0.15
"""[rad/s] PID output − measured speed above which a motor must give torque (a healthy servo gives
kv · gear · 0.15 ≈ 0.05 N m; a free one none): with |torque| < `NO_TORQUE` the sample counts as over."""
FLAT = 1e-9
"""Relative difference under which two |torque| readings are the same ceiling (a limit clips exactly)."""
NOISE_WINDOW = 1.0
"""[s] window of the noise statistic."""
NOISE_MEAN = 0.3
"""Encoder noise needs |mean r{i}_model| over the window below this × its noise statistic."""
SETTLE = 2.0
"""[s] after a fault the fast test confirmed, the slow tests (worn, bias, noise) wait this long: the
fault and the reconfiguration shake the other wheels, which is not a second fault."""
FAST_KINDS = ("locked", "free", "weak", "encoder_stuck", "encoder_noise")
"""Wheel-level kinds: their confirmation pauses the slow tests."""
WARMUP = 1.0
"""[s] the yaw regression reports nothing before it has seen this much (its estimates start at 0)."""
FIT_WINDOW = 1.0
"""[s] weighting time of the yaw fits' squared prediction errors."""
FIT_RATIO = 0.5
"""A worn-wheel fit must leave less than this fraction of the null fit's squared error."""
BIAS_RATIO = 0.9
"""A gyro bias fits every hypothesis alike: no wheel fit may leave less than this fraction of the null's
squared error (a worn wheel does, well before `FIT_RATIO`)."""
NOISE_HOLD = 4.0
"""Encoder noise must hold this many × ``hold`` (a worn wheel's drop onto its smaller rollers shakes it for
a few tenths of a second)."""
BIAS_HOLD = 6.0
"""A gyro bias must hold this many × ``hold``: a worn wheel whose speed hardly varies (wheel 1 on the
lemniscate turns at 2.4-5 rad/s) first looks like a bias; the wheel fit needs a few seconds to win."""
SLIP_GATE = 0.1
"""[rad/s] samples with a wheel-model residual above this are left out of the yaw fits."""


class DiagnosisMonitor:
    """Watches a run's samples and confirms faults (module docstring); an experiment observer.

    Args:
        pid_period: The sample period in [s] (the wheel PID's).
        thresholds: Detection settings (default: the calibrated ones).
        params: Robot geometry, motor limit and response (`twin.params`).
        motor: The wheel model (`twin.types.MotorModel`); None: the twin's motors from ``params``
            (`RobotParams.motor_model`). A plant's own is its ``motor_model`` (the kinematic plant's:
            the identified first order, no ramp).
    """

    reads = frozenset({"odometry", "wheels", "motor_effort", "gyro"})
    """What it reads of the robot each sample (`twin.experiments.loop.Observer`)."""

    def __init__(
        self,
        pid_period: float,
        thresholds: Thresholds | None = None,
        params: RobotParams = ROBOTINO4,
        motor: MotorModel | None = None,
    ) -> None:
        self.dt = float(pid_period)
        self.th = thresholds or Thresholds.of()
        self.params = params
        # each wheel's own motor: the ramp into its lag, settling at its loop gain
        model = params.motor_model() if motor is None else motor
        self._k, self._taus, self._ramp = list(model.gains), list(model.taus), model.ramp
        self._limit = params.wheel_speed_limit
        self._torque_limit = params.motor_torque_limit
        self._servo = params.motor_kv * params.gear_ratio  # [N m per rad/s of wheel speed error]
        self._yaw_gain = params.wheel_radius / (3.0 * params.wheel_distance)
        self._j_inv_r = (kinematics.jacobian_inverse(params) * params.wheel_radius).tolist()
        lam = math.exp(-self.dt / self.th.yaw_window)
        self._lam = lam
        self._le = math.exp(-self.dt / FIT_WINDOW)
        self.reset()
        self.listeners: list[Any] = []
        """Callables ``f(Detection)`` told of each detection as it is confirmed (e.g. the tolerance)."""
        self.cost = 0.0
        """Wall time spent in `update` [s]."""

    def reset(self) -> None:
        """Forget everything (a new run)."""
        self._w = [0.0, 0.0, 0.0]  # motor model state [rad/s]
        self._u = [0.0, 0.0, 0.0]  # the ramped set point at the end of the last period [rad/s]
        self._gyro_prev: float | None = None
        self._count = [0, 0, 0]
        self._ceil: list[list[float]] = [[], [], []]
        self._onset = [0.0, 0.0, 0.0]
        self._window: list[list[tuple[float, ...]]] = [[], [], []]
        # yaw fits, scalar: null b (p0); wheel i: (c_i, b) with P = [[a, b], [b, d]]
        self._b0, self._p0 = 0.0, 1e3
        self._th = [[0.0, 0.0] for _ in range(3)]
        self._P = [[1e3, 0.0, 1e3] for _ in range(3)]
        self._err = [0.0, 0.0, 0.0, 0.0]
        self._seen = 0.0
        self._last_fast = -math.inf
        self._over_since: dict[tuple[str, int | None], float] = {}
        self._r_prev = [0.0, 0.0, 0.0]
        n = max(1, round(NOISE_WINDOW / self.dt))
        self._n_noise = n
        self._dr2: deque[tuple[float, float, float]] = deque(maxlen=n)
        self._rh: deque[tuple[float, float, float]] = deque(maxlen=n)
        self._sum_dr2 = [0.0, 0.0, 0.0]
        self._sum_r = [0.0, 0.0, 0.0]
        self.detections: list[Detection] = []
        self._found: set[tuple[str, int | None]] = set()
        self._faulty: set[int] = set()
        self.last = dict.fromkeys(RESIDUAL_COLUMNS, math.nan)
        self.samples = 0
        self.peaks = {"speed": 0.0, "worn": 0.0, "bias": 0.0, "noise": 0.0, "fit_ratio": 1.0}
        """Largest value each test statistic reached (for the calibration on fault-free runs): speed, the
        smallest |r{i}_model| over ``confirm`` consecutive eligible samples [rad/s]; worn, the best fit's
        estimate when it explains the yaw residual (`FIT_RATIO`) [-]; bias, |b| [rad/s]; noise, the noise
        statistic where the mean condition holds [rad/s]; fit_ratio, the smallest best-wheel-fit / null
        error ratio while that fit's worn estimate is over its threshold [-] (`FIT_RATIO` must stay below)."""
        self._recent: deque[list[float]] = deque(maxlen=self.th.confirm)

    # ------------------------------------------------------------------------------------ observer
    def on_sample(self, s: Any) -> None:
        self.update(s.t, s.readings, s.command)

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        pass

    # --------------------------------------------------------------------------------------- update
    def update(self, t: float, rd: Any, command: np.ndarray | None = None) -> list[Detection]:
        """One sample: residuals into `last`, returns the detections confirmed now (plain floats inside:
        numpy's per-call overhead on 3-vectors cost more than the arithmetic)."""
        t0 = time.perf_counter()
        new: list[Detection] = []
        if rd.wheel_measured is None or rd.wheel_set_point is None:
            self.cost += time.perf_counter() - t0
            return new
        meas = rd.wheel_measured.tolist()
        sp = rd.wheel_set_point.tolist()
        r_model = self._model_residuals(meas, sp)
        gyro = None if rd.gyro is None else float(rd.gyro[2])
        r_yaw = math.nan if gyro is None else self._yaw_residual(gyro, meas)
        eff = None if rd.motor_effort is None else rd.motor_effort.tolist()
        self._log_residuals(meas, sp, r_model, r_yaw, command)
        self.samples += 1
        self._wheel_test(new, t, meas, sp, r_model, r_yaw, eff)
        self._noise_test(new, t, r_model)
        if gyro is not None:
            self._yaw_test(new, t, meas, r_model, r_yaw)
        self.cost += time.perf_counter() - t0
        return new

    def _model_residuals(self, meas: list[float], sp: list[float]) -> list[float]:
        """Step each wheel's motor model over the period: measured − modelled speed per wheel [rad/s]."""
        lim, gain, taus = self._limit, self._k, self._taus
        r_model = [0.0, 0.0, 0.0]
        target = [min(max(sp[i], -lim), lim) for i in range(3)]
        # the controller ramps the three set points together (`twin.robot.sim.Twin`) into the motor's lag
        u0 = self._u
        u1, t_ramp = ramp_step(u0, target, self._ramp, self.dt)
        for i in range(3):
            mean, self._w[i] = lagged_ramp(u0[i], u1[i], self._w[i], t_ramp, self.dt, taus[i])
            r_model[i] = meas[i] - gain[i] * mean
        self._u = u1
        return r_model

    def _yaw_residual(self, gyro: float, meas: list[float]) -> float:
        """The gyro's yaw rate (mean over the period) − the encoders' [rad/s]."""
        g_mean = gyro if self._gyro_prev is None else 0.5 * (gyro + self._gyro_prev)
        self._gyro_prev = gyro
        return g_mean - self._yaw_gain * (meas[0] + meas[1] + meas[2])

    def _log_residuals(
        self, meas: list[float], sp: list[float], r_model: list[float], r_yaw: float, command: Any
    ) -> None:
        """The PID, model, yaw and (with ``command``) twist residuals into `last`."""
        last = self.last
        for i in range(3):
            last[_PID_COLS[i]] = sp[i] - meas[i]
            last[_MODEL_COLS[i]] = r_model[i]
        last["r_yaw"] = r_yaw
        if command is not None:
            j = self._j_inv_r
            cmd = command.tolist() if hasattr(command, "tolist") else list(command)
            for k, name in enumerate(("rvx_twist", "rvy_twist", "romega_twist")):
                jk = j[k]
                last[name] = cmd[k] - (jk[0] * meas[0] + jk[1] * meas[1] + jk[2] * meas[2])

    def _eligible(self, meas: list[float], r_model: list[float], eff: list[float] | None) -> list[float]:
        """|r_model| per wheel, 0 for a healthy motor at its torque limit; tracks the speed peak."""
        stall = STALL * self._torque_limit
        eligible = [abs(r) for r in r_model]
        if eff is not None:
            for i in range(3):
                if abs(eff[i]) >= stall and abs(meas[i]) >= STILL:
                    eligible[i] = 0.0  # a healthy motor at its torque limit lags its (unlimited) model
        self._recent.append(eligible)
        if len(self._recent) == self.th.confirm:
            worst = max(map(min, zip(*self._recent, strict=True)))
            if worst > self.peaks["speed"]:
                self.peaks["speed"] = worst
        return eligible

    def _wheel_test(
        self,
        new: list[Detection],
        t: float,
        meas: list[float],
        sp: list[float],
        r_model: list[float],
        r_yaw: float,
        eff: list[float] | None,
    ) -> None:
        """The fast wheel test: each wheel's samples over threshold, counted until ``confirm`` classifies."""
        eligible = self._eligible(meas, r_model, eff)
        gain = self._k
        for i in range(3):
            over = eligible[i] > self.th.speed_threshold
            # what the motor is asked is the ramped set point, not yet the PID's output
            if eff is not None and abs(eff[i]) < NO_TORQUE and abs(gain[i] * self._u[i] - meas[i]) > FREE_PID:
                over = True  # a healthy servo gives kv·gear·(set point − speed): >= 0.05 N m here
            if abs(meas[i]) < STILL and abs(meas[i] - r_model[i]) > ASKED:  # the model turns it
                over = True  # still although asked to move: a slow wheel's lock or stuck encoder
            if (
                eff is not None
                and abs(r_model[i]) > LAG  # `_plateau_test`'s first condition, without the call
                and i + 1 not in self._faulty
                and self._count[i] + over < self.th.confirm
            ):
                self._plateau_test(new, i, t, eff[i], r_model[i])
            if over:
                e = math.nan if eff is None else eff[i]
                self._count_over(new, i, t, (r_model[i], meas[i], r_yaw, e, sp[i]))
            else:
                self._count[i] = 0

    def _count_over(self, new: list[Detection], i: int, t: float, sample: tuple[float, ...]) -> None:
        """Wheel i over its threshold: into its window; at ``confirm`` samples, classify or slide."""
        if self._count[i] == 0:
            self._onset[i] = t - self.dt
            self._window[i] = []
        self._count[i] += 1
        self._window[i].append(sample)
        if self._count[i] >= self.th.confirm and i + 1 not in self._faulty:
            found = self._classify(i)
            if found is not None:
                kind, value, why = found
                new.append(self._confirm(kind, i + 1, t, self._onset[i], value, why))
            else:  # slide the window: the last `confirm` samples decide
                self._window[i] = self._window[i][1:]

    def _slide_noise_window(self, r_model: list[float]) -> None:
        """This sample's squared change and residual into the NOISE_WINDOW sums, the oldest out."""
        n = self._n_noise
        rp = self._r_prev
        dr2 = ((r_model[0] - rp[0]) ** 2, (r_model[1] - rp[1]) ** 2, (r_model[2] - rp[2]) ** 2)
        self._r_prev = r_model
        if len(self._dr2) == n:
            old, old_r = self._dr2[0], self._rh[0]
            for i in range(3):
                self._sum_dr2[i] -= old[i]
                self._sum_r[i] -= old_r[i]
        self._dr2.append(dr2)
        self._rh.append((r_model[0], r_model[1], r_model[2]))
        for i in range(3):
            self._sum_dr2[i] += dr2[i]
            self._sum_r[i] += r_model[i]

    def _noise_test(self, new: list[Detection], t: float, r_model: list[float]) -> None:
        """The encoder noise test: RMS of the sample-to-sample change and the mean, over NOISE_WINDOW."""
        self._slide_noise_window(r_model)
        n = self._n_noise
        last = self.last
        full = len(self._dr2) == n
        for i in range(3):
            noise = math.sqrt(max(0.0, self._sum_dr2[i]) / len(self._dr2))
            last[_NOISE_COLS[i]] = noise
            if full:
                # white noise: RMS(Δr) = √2 σ and a mean near 0; a wheel fault biases r instead
                white = abs(self._sum_r[i] / n) < NOISE_MEAN * noise
                if white and noise > self.peaks["noise"]:
                    self.peaks["noise"] = noise
                hit = white and noise > self.th.noise_threshold and i + 1 not in self._faulty
                if hit or self._over_since:  # `_slow` does nothing else (a call per wheel and sample)
                    self._slow(
                        new, "encoder_noise", i + 1, t, hit, noise / math.sqrt(2.0), NOISE_HOLD * self.th.hold
                    )

    def _yaw_test(
        self, new: list[Detection], t: float, meas: list[float], r_model: list[float], r_yaw: float
    ) -> None:
        """The yaw regression bank: a worn wheel or a gyro bias from the fits of the yaw residual."""
        last = self.last
        if max(abs(r_model[0]), abs(r_model[1]), abs(r_model[2])) <= SLIP_GATE:
            self._fit(meas, r_yaw * self.dt)
            self._seen += self.dt
        worn = [-self._th[i][0] / self._yaw_gain for i in range(3)]
        bias = self._b0
        for i in range(3):
            last[_WORN_COLS[i]] = worn[i]
        last["gyro_bias_est"] = bias
        if self._seen >= WARMUP:
            self._worn_or_bias(new, t, worn, bias)

    def _worn_or_bias(self, new: list[Detection], t: float, worn: list[float], bias: float) -> None:
        """Which fit explains the yaw residual: a worn wheel (its fit) or a gyro bias (every fit alike)."""
        errs = self._err[1:]
        best = errs.index(min(errs))
        explained = errs[best] < FIT_RATIO * self._err[0]
        if explained:
            self.peaks["worn"] = max(self.peaks["worn"], worn[best])
        if self._err[0] > 0 and worn[best] > self.th.worn_threshold:
            self.peaks["fit_ratio"] = min(self.peaks["fit_ratio"], errs[best] / self._err[0])
        for i in range(3):
            hit = worn[i] > self.th.worn_threshold and best == i and explained
            hit = hit and i + 1 not in self._faulty
            if hit or self._over_since:
                self._slow(new, "worn", i + 1, t, hit, worn[i])
        worn_fit = explained and worn[best] > self.th.worn_threshold
        worn_like = worn_fit or errs[best] < BIAS_RATIO * self._err[0]
        if not worn_like:
            self.peaks["bias"] = max(self.peaks["bias"], abs(bias))
        self._slow(
            new,
            "gyro_bias",
            None,
            t,
            abs(bias) > self.th.bias_threshold and not worn_like,
            bias,
            hold=BIAS_HOLD * self.th.hold,
        )

    # ------------------------------------------------------------------------------------ internals
    def _fit(self, meas: list[float], y: float) -> None:
        """One step of the four recursive least-squares fits (closed form for 1 and 2 parameters)."""
        lam, dt, le = self._lam, self.dt, self._le
        e = y - self._b0 * dt  # null: y = b dt
        self._err[0] = le * self._err[0] + (1.0 - le) * e * e
        k = self._p0 * dt / (lam + dt * self._p0 * dt)
        self._b0 += k * e
        self._p0 = (self._p0 - k * dt * self._p0) / lam
        for i in range(3):
            x1, x2 = meas[i] * dt, dt
            th, P = self._th[i], self._P[i]
            pa, pb, pd = P
            e = y - (th[0] * x1 + th[1] * x2)
            self._err[i + 1] = le * self._err[i + 1] + (1.0 - le) * e * e
            q1, q2 = pa * x1 + pb * x2, pb * x1 + pd * x2  # P φ
            den = lam + x1 * q1 + x2 * q2
            k1, k2 = q1 / den, q2 / den
            th[0] += k1 * e
            th[1] += k2 * e
            P[0] = (pa - k1 * q1) / lam
            P[1] = (pb - k1 * q2) / lam
            P[2] = (pd - k2 * q2) / lam

    def _plateau_test(self, new: list[Detection], i: int, t: float, eff: float, r: float) -> None:
        """A torque ceiling below the rated limit, met again and again while the wheel lags: a weak motor."""
        a = abs(eff)
        if not (abs(r) > LAG and NO_TORQUE < a < PLATEAU * self._torque_limit):
            return
        seen = self._ceil[i]
        hits = sum(1 for v in seen if abs(v - a) <= FLAT * a)
        seen.append(a)
        if len(seen) > 50:
            seen.pop(0)
        if hits + 1 >= self.th.confirm:
            why = (
                f"motor {i + 1} meets a torque ceiling at {a:.4f} N m ({hits + 1} times while lagging), "
                f"below its rated {self._torque_limit:g} N m"
            )
            new.append(self._confirm("weak", i + 1, t, t - self.dt, a / self._torque_limit, why))

    def _slow(
        self,
        new: list[Detection],
        kind: str,
        wheel: int | None,
        t: float,
        hit: bool,
        value: float,
        hold: float | None = None,
    ) -> None:
        key = (kind, wheel)
        if not hit or t - self._last_fast < SETTLE:
            if self._over_since:
                self._over_since.pop(key, None)
            return
        since = self._over_since.setdefault(key, t)
        hold = self.th.hold if hold is None else hold
        if t - since >= hold - 1e-9 and key not in self._found:
            why = f"{kind} estimate {value:.4g} over its threshold for {hold:g} s"
            new.append(self._confirm(kind, wheel, t, since - self.dt, value, why))

    def _classify(self, i: int) -> tuple[str, float | None, str] | None:
        """The kind of wheel i's fault from the confirm window, or None when the torque readings show no
        motor fault (a lag with an unremarkable torque: the floor, not the motor)."""
        win = np.array(self._window[i])
        r, meas, ryaw, eff, sp = win[:, 0], win[:, 1], win[:, 2], win[:, 3], win[:, 4]
        still = bool(abs(meas[-1]) < STILL)  # the last sample: a brake takes one period to hold
        has_eff = not np.any(np.isnan(eff))
        w = i + 1
        rho = None if np.any(np.isnan(ryaw)) else ryaw / (-self._yaw_gain * r)
        gyro_turns = rho is not None and bool(np.all((rho > RHO_SENSOR[0]) & (rho < RHO_SENSOR[1])))
        if has_eff:
            tq = abs(eff[-1])
            if float(np.max(np.abs(eff))) < NO_TORQUE:  # on every sample of the window
                return "free", None, f"motor {w} gives no torque ({tq:.1e} N m) yet lags its set point"
            # a stalled motor gives kv·gear·|set point| up to its limit; a turning one far less
            stall = min(self._torque_limit, self._servo * abs(sp[-1]))
            if still and tq >= STALL * stall:
                # a turning wheel behind a stuck encoder saturates its motor too while the controller's
                # ramp catches up with the PID's wind-up; the gyro tells them apart (a locked wheel's
                # robot turns as the encoders say)
                if gyro_turns and rho is not None and bool(np.all(np.abs(meas) < STILL)):
                    why = f"encoder {w} reads still, the gyro sees the wheel turn (ρ {rho.min():.2f}.."
                    return "encoder_stuck", None, why + f"{rho.max():.2f}), its motor at {tq:.3f} N m"
                return "locked", None, f"wheel {w} stands still with its motor stalled at {tq:.3f} N m"
            if bool(np.all(np.abs(meas) < STILL)):  # a noisy encoder is not still twice in a row
                why = f"encoder {w} reads still, its motor turns freely ({tq:.3f} of {stall:.3f} N m stall)"
                return "encoder_stuck", None, why
            ceiling = abs(eff[-1]) < PLATEAU * self._torque_limit and np.all(
                np.abs(np.abs(eff) - abs(eff[-1])) <= FLAT * abs(eff[-1])
            )
            if ceiling:
                return "weak", tq / self._torque_limit, f"motor {w} lags at a torque ceiling of {tq:.4f} N m"
        if rho is not None:
            if gyro_turns:
                kind = "encoder_stuck" if bool(np.all(np.abs(meas) < STILL)) else "encoder_noise"
                why = f"the gyro sees wheel {w} turn as its model says, its encoder does not"
                return kind, None, why + f" (ρ {rho.min():.2f}..{rho.max():.2f})"
        if has_eff:
            return None
        if still:
            return "locked", None, f"wheel {w} stands still against its set point"
        return "free", None, f"wheel {w} turns unlike its model"

    def _confirm(
        self, kind: str, wheel: int | None, t: float, onset: float, value: float | None, why: str
    ) -> Detection:
        d = Detection(kind, wheel, float(t), float(onset), value, why)
        self._found.add((kind, wheel))
        if wheel is not None and kind != "worn":
            self._faulty.add(wheel)
        if kind in FAST_KINDS:
            self._last_fast = t
        self.detections.append(d)
        for listener in self.listeners:
            listener(d)
        return d

    @property
    def faulty_wheels(self) -> set[int]:
        """Wheels (1..3) with a confirmed fault that the fast test found."""
        return set(self._faulty)
