"""Pitots compared with each other only: the case of an airspeed-only source with no ground velocity.

Without a ground velocity (and without vanes) no kinematic model predicts the airspeed: the five-state
model could not observe alpha and beta, and the wind model needs GPS. Pretending would isolate a lone
pitot at its first full window (seen on a real ALFA flight with its GPS removed). What can still be
done honestly is a cross-check: each pitot against the median of the readings, through the shared
monitor (:mod:`adsmon.core.monitor`): windowed MSE, noise from the pairwise differences, isolation only
of a probe that disagrees with another, silence and stuck readings. Two pitots failing the same way
outvote the third here, as in any vote: only a model can tell them apart. A single pitot is read and
counted, never judged.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .borrow import borrowed, keep_alive
from .config import EngineConfig
from .engine import MonitoredModel, kernel_outputs, landed_steps, probe_parameters, run_in_chunks
from .kernel import MODE_ADAPTIVE, MODE_PLAIN, consolidated
from .monitor import (
    C_AIR_USED,
    C_GAPS,
    C_NOT_MONITORED,
    D_LANDED,
    D_SLOW,
    EV_DATA_GAP,
    event,
    median,
    monitor_variables,
    note_rejected,
    restart_calibration,
    restart_windows,
    settled,
    take_air_and_attitude,
    update_phase,
)
from .types import ProbeLayout, StepBatch, StepOutputs

MODEL_NAME = "cross-check (airspeed probes against each other: no ground velocity, no model)"


@njit(cache=True, error_model="numpy", nogil=True)
def run_crosscheck_steps(
    mode, t, att, att_fresh, z, z_fresh, landed, prm, fprm, scal, phase, mon, counts, outs, evb
):
    """The cross-check over ``len(t)`` steps; ``fprm = [min_airspeed, phase_hold_s, settle_s, gap_s]``.

    Returns the number of steps done (fewer when the event buffers are nearly full).
    """
    # Borrowed views (no reference counting, see :mod:`adsmon.core.borrow`): the caller owns these.
    t, att, att_fresh, z, z_fresh, landed = borrowed((t, att, att_fresh, z, z_fresh, landed))
    prm, fprm, scal, phase, mon, counts, outs, evb = borrowed(
        (prm, fprm, scal, phase, mon, counts, outs, evb)
    )
    min_airspeed, phase_hold_s, settle_s, gap_s = fprm[0], fprm[1], fprm[2], fprm[3]
    o_state, o_bias, o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median, o_isolated, o_q = outs
    isolated, last_z, last_fresh, last_att, r_eff = mon[5], mon[7], mon[8], mon[23], mon[22]
    n = t.shape[0]
    n_probes = z.shape[1]
    cap = evb[0].shape[0]
    per_step_events = 2 * n_probes + 8
    owned = (
        np.zeros(n_probes, dtype=np.int64),
        np.zeros(3, dtype=np.int64),
        np.zeros(n_probes, dtype=np.bool_),
        np.zeros(max(n_probes * n_probes, 4)),
        np.zeros(3),
        np.zeros(3),
        np.zeros((6, 3)),
    )
    var_of_probe, n_per_var, valid, scratch, pred_v, pvar_v, res = borrowed(owned)
    n_per_var[0] = n_probes
    mon_outs = (o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median)
    adaptive = mode == MODE_ADAPTIVE and n_probes >= 2
    for k in range(n):
        if evb[7][0] + per_step_events > cap:
            keep_alive(owned)
            return k
        tk = t[k]
        n_valid, _, rejected = take_air_and_attitude(
            k, tk, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, last_z, counts
        )
        if rejected:
            note_rejected(tk, scal, evb)
        for j in range(n_probes):
            o_isolated[k, j] = isolated[j]
        v_cons = consolidated(0, last_z, var_of_probe, isolated, scratch)
        ok = not landed[k] and v_cons >= min_airspeed
        change = update_phase(tk, ok, D_LANDED if landed[k] else D_SLOW, phase, phase_hold_s, evb)
        if phase[0] != 1.0:
            counts[C_NOT_MONITORED] += n_valid
            scal[0] = tk
            continue
        if change == 1:
            restart_windows(mon, prm, tk)
            restart_calibration(mon)
        elif not (tk - scal[0] > 0.0) or tk - scal[0] > gap_s:
            counts[C_GAPS] += 1
            event(evb, tk, EV_DATA_GAP, -1, 0, np.nan, np.nan, 0)
            restart_windows(mon, prm, tk)
        scal[0] = tk
        counts[C_AIR_USED] += n_valid
        if n_valid == 0 and not adaptive:
            continue
        # The prediction is the median of this step's readings; its own noise is about a probe's.
        m = 0
        for j in range(n_probes):
            if valid[j] and not isolated[j]:
                scratch[m] = z[k, j]
                m += 1
        if m == 0:
            for j in range(n_probes):
                if valid[j]:
                    scratch[m] = z[k, j]
                    m += 1
        pred = median(scratch, m) if m > 0 else np.nan
        r_mean, n_r = 0.0, 0
        for j in range(n_probes):
            if math.isfinite(r_eff[j]) and r_eff[j] > 0.0:
                r_mean += r_eff[j]
                n_r += 1
        pvar = r_mean / n_r if n_r > 0 else prm[0][0]
        pred_v[0] = pred
        pvar_v[0] = pvar
        decide = settled(tk, phase, settle_s) and ok
        monitor_variables(
            k,
            tk,
            z[k],
            valid,
            pred_v,
            pvar_v,
            var_of_probe,
            n_per_var,
            prm,
            mon,
            mon_outs,
            evb,
            adaptive,
            decide,
            0,  # no variable measured but by its probes: none coasts
            scratch,
            res,
        )
        o_state[k, 0] = o_fused[k, 0]
        for j in range(n_probes):
            o_isolated[k, j] = isolated[j]
    keep_alive(owned)
    return n


class CrossCheck(MonitoredModel):
    """Airspeed probes judged against each other (no model); see the module docstring.

    Parameters
    ----------
    layout : ProbeLayout
        Airspeed probes only (``counts = (n, 0, 0)``); with one probe nothing is judged.
    config : EngineConfig
        ``tas`` (noise prior, window, threshold), ``min_airspeed_m_s``, ``silent_after_s``,
        ``stuck_after_s``, ``phase_hold_s``, ``settle_s``.

    Outputs: ``state[:, 0]`` and ``fused[:, 0]`` are the consolidated airspeed; alpha, beta and the
    attitude are NaN.
    """

    name = "adaptive-ekf"
    model = MODEL_NAME
    _mode = MODE_ADAPTIVE

    def __init__(self, layout: ProbeLayout, config: EngineConfig | None = None) -> None:
        if layout.counts[0] < 1 or layout.counts[1] or layout.counts[2]:
            raise ValueError("the cross-check takes airspeed probes only")
        self.layout = layout
        self.config = config or EngineConfig()
        # Probes against their own median: a common error is invisible, so no common-mode test.
        self._probe_params = probe_parameters(layout, self.config, common_mode_factor=0.0)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next step starts a new flight."""
        self._scal = np.array([np.nan, 0.0, -np.inf])
        self._phase = np.array([0.0, np.nan, np.nan])
        self._new_monitor()

    def run(self, batch: StepBatch) -> StepOutputs:
        """Process the steps of ``batch``."""
        m, cfg = self._monitor, self.config
        landed = landed_steps(batch)
        fprm = np.array([cfg.min_airspeed_m_s, cfg.phase_hold_s, cfg.settle_s, cfg.gap_s])

        def advance(out: StepOutputs, start: int) -> int:
            return run_crosscheck_steps(
                self._mode,
                batch.t[start:],
                batch.attitude[start:],
                batch.attitude_fresh[start:],
                batch.probes[start:],
                batch.probes_fresh[start:],
                landed[start:],
                self._probe_params,
                fprm,
                self._scal,
                self._phase,
                m.arrays,
                m.counts,
                kernel_outputs(out, start),
                m.buffers,
            )

        return run_in_chunks(batch, self.layout, m, advance)


class PlainCrossCheck(CrossCheck):
    """The cross-check's plain baseline: the mean of every pitot, nothing judged."""

    name = "plain-ekf"
    _mode = MODE_PLAIN
