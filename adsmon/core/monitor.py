"""The probe monitor every model shares: windowed MSE, self-calibrated noise, health, silence, fusion.

Written once and called by the five-state kernel (:mod:`adsmon.core.kernel`), the pitot-only wind
kernel (:mod:`adsmon.core.wind`) and the readable reference (:mod:`adsmon.core.reference`). A model
hands it, per variable and step, each probe's innovation against its prediction and the predicted
output variance ``H P H'``; the monitor does the rest (eqs. 27-30 of the paper, and what the real world
needs beyond them):

- **Noise from the data.** With two or more probes the pairwise differences cancel the true value,
  gusts and manoeuvres: ``var(z_i - z_j) = s_i^2 + s_j^2``, solved per probe (three or more probes:
  the median over the pairs of the others, so one faulty probe does not spoil the rest). A single
  probe learns from its own innovations. While the filter settles the statistics are plain means;
  after it they learn slowly (``NOISE_TAU_S``), clipped at 4 sigma, and only while the pair agrees:
  a probe whose noise grows or that drifts away is caught before its estimate follows it, and a
  faulty probe never inflates its partners' noise. Pairs with an isolated probe are frozen. The
  configured sigma is the prior and the floor.
- **Model mismatch, not isolation.** A probe off the model is isolated only if it also disagrees
  with another healthy probe (their windowed difference beyond what their noise explains), or has
  none left to compare with. When every healthy probe of a variable exceeds its threshold while they
  agree with each other, the model is the first suspect (its noise, an IMU bias, a gust): a
  ``model_mismatch`` event, the variable's state re-initialised from the probes and its process
  noise raised, no probe isolated.
- **Common mode.** What the model accepts from the probes beyond what the IMU explains (each
  step's correction by the updates, each re-initialisation's jump) is summed over 20 s, less its
  usual rate (an IMU bias not yet learnt): a gust or turbulence comes and goes, a common error
  (every pitot iced, a runaway of all) keeps adding up. Beyond the variable's
  ``common_mode_limit`` (for the angles as the wind across the airflow, m/s), every probe is
  isolated with ``detail: common_mode``; in turbulence the limit grows with the corrections' RMS.
  A witness of the model's error (the five-state model's lift airspeed) that moved beyond the
  limit over the window, the way the model's value moved, isolates them too, without waiting for
  the usual rate; those probes are held out until their readings come back to the witness.
- **A dispute of every probe settled by the IMU.** Where every healthy probe of the airspeed is in a
  dispute (two drifting together against the third), the model has followed the majority; each
  probe's reading less the IMU's own prediction (the model's less the corrections the probes made)
  says which probes held their course, and in calm air those alone are fused and kept
  (``HELD_BUCKETS``). Where that prediction cannot judge (the wind model's airflow turned) and one
  probe parted slowly from the others, the dispute waits a while: no probe of it goes on its MSE
  (``LONE_WAIT_MAX_S``).
- **Stuck.** A reading that has not changed for ``stuck_after_s`` while another probe of the
  variable moves is isolated with ``detail: stuck`` (a frozen vane, even in steady flight), and comes
  back once it moves.
- **Process noise from the innovations.** The consolidated innovation's mean square over the
  expected ``H P H' + R`` raises or lowers a gain on the variable's process noise (innovation
  covariance matching), only while the probes agree with each other (a fault is differential and
  must not teach the filter to follow it).
- **The value given, in moving air, weighs each probe by its own noise.** Eq. 30's MSE weights carry
  the judgement and feed the model's update; but a gust adds the same to every probe's MSE, so in
  turbulence they become equal and the given value is as noisy as a plain mean. Where the air moves
  (``CALM_Q_GAIN``) or the MSEs' common part exceeds each probe's noise, the given value
  (``StepOutputs.fused``, and the estimate through the update's gain) weighs the same probes by
  their noise from the pairs (``OUTPUT_NOISE_FLOOR_RATIO``). Nothing judged depends on it.
- **Alpha coasts, for a while, where every vane is in a dispute in moving air.** A pair oscillating
  in phase against the third carries the model in turbulence; for at most ``COAST_S`` from the
  dispute's start no vane is fused and alpha coasts on the IMU and the lift relation (the
  variables the model measures otherwise, ``witnessed``), which judges the vanes.
- **Never a drifting output.** While no probe of a variable is healthy, the output is the median of
  its readings (flagged in ``StepOutputs.median``), not the model coasting; unless its witness was
  read within ``CM_SYNTHETIC_FRESH_S`` (or alpha coasts, above): the model the witness feeds is
  then the value.

Everything works on preallocated arrays (the compiled kernels' convention); the state lives in
:class:`MonitorState`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Fused multiply-add and reassociation in the pure arithmetic (never the no-NaN/no-inf
# assumptions: NaN marks what is not known yet).
ARITHMETIC = {"contract", "reassoc", "arcp", "nsz"}

# Event codes (the order of adsmon.core.types.EVENT_KINDS).
EV_ISOLATED = 0
EV_READMITTED = 1
EV_VARIABLE_LOST = 2
EV_VARIABLE_RESTORED = 3
EV_DATA_GAP = 4
EV_REJECTED_INPUT = 5
EV_FILTER_RESET = 6
EV_MODEL_MISMATCH = 7
EV_MODEL_RESTORED = 8
EV_MONITORING_STARTED = 9
EV_MONITORING_STOPPED = 10

#: Event ``detail`` codes and their text.
DETAILS = (
    "",
    "silent",
    "common_mode",
    "the probes agree with each other, not with the model",
    "",
    "airborne",
    "airspeed below the minimum",
    "on the ground (landed state)",
    "ground speed below the minimum",
    "stuck",
)
D_NONE = 0
D_SILENT = 1
D_COMMON_MODE = 2
D_PROBES_AGREE = 3
D_AIRBORNE = 5
D_SLOW = 6
D_LANDED = 7
D_GROUND_SLOW = 8
D_STUCK = 9

# Counters (adsmon.core.engine.COUNT_NAMES).
C_REJECTED_IMU = 0
C_REJECTED_AIR = 1
C_REJECTED_ATTITUDE = 2
C_GAPS = 3
C_RESETS = 4
C_UNINITIALISED = 5
C_AIR_USED = 6
C_ATTITUDE_USED = 7
C_AIR_NO_VELOCITY = 8
C_NOT_MONITORED = 9
N_COUNTS = 10

#: Fusion weights use max(MSE, MSE_FLOOR_RATIO * R): a noise-free probe does not get an infinite weight.
MSE_FLOOR_RATIO = 1e-9
#: The value given to the crew weighs each fused probe by its own noise (its pair statistics: a
#: gust moves every probe alike and leaves their differences alone), never by less than this
#: fraction of its configured variance (a frozen probe in still air looks noise-free). The
#: model's update keeps eq. 30's MSE weights, which carry the judgement. Only in moving air (a
#: process-noise gain above CALM_Q_GAIN: in calm air the MSE weights do better, for they also see
#: each probe's offset, a scale error's) or where the part of the MSEs common to every probe
#: exceeds each probe's noise, while the probes' pairs agree (every one below CALM_DISAGREE) and
#: each reading is within GIVEN_GATE_SIGMAS of its noise from the noise-weighted value; else the
#: given value is the model's fusion.
OUTPUT_NOISE_FLOOR_RATIO = 0.05
GIVEN_GATE_SIGMAS = 3.0
#: At most one rejected_input event per this many seconds (the counters hold every rejection).
REJECT_EVENT_SPACING_S = 1.0
#: A probe is silent after max(silent_after_s, SILENT_INTERVALS x its usual interval) without a reading.
SILENT_INTERVALS = 5.0
#: After the settling period, noise statistics (pair offsets and variances, a lone probe's
#: innovations) average over this long: a fault decided in seconds never teaches them its error.
NOISE_TAU_S = 60.0
#: Single-probe innovation statistics average over at most this many samples while settling.
NOISE_SAMPLES = 500
#: After the first window, one pair difference moves the noise estimate by at most this many sigma.
NOISE_CLIP_SIGMA = 4.0
#: Two probes disagree when their windowed normalised squared deviation (about 1 when they agree:
#: each one's noise explains their difference) exceeds this.
DISAGREE = 2.0
#: After settling, a pair's statistics learn only while it agrees this well (a pair that starts to
#: disagree is a fault in the making, not new noise to learn).
CALM_DISAGREE = 1.5
#: Two probes also disagree when the windowed mean of their deviation from the usual offset is this
#: many of its standard errors away from zero: a slow drift or a bias hides in a noisy partner's
#: squared deviations long after its mean shows it.
MEAN_DISAGREE_Z = 5.0
#: A window fitted to a slow probe's rate keeps at least this many samples.
MIN_WINDOW_SAMPLES = 10
#: Smoothing of the innovation ratio, per air-data sample.
RATIO_GAIN = 0.02
#: Exponent of the process-noise gain's adaptation per air-data sample, and its bounds.
Q_ADAPT_EXPONENT = 0.05
Q_GAIN_MAX = 1e6
#: Calm air: a process-noise gain at most this (10^3 and more in turbulence and gust fronts).
CALM_Q_GAIN = 100.0
#: A reading that has not changed by more than this fraction of itself is the same reading (a frozen
#: vane repeats its value; a float32 log keeps it exactly, arithmetic within an ulp).
STUCK_TOLERANCE = 1e-6
#: A mismatch raises the process-noise gain by this factor.
MISMATCH_Q_BOOST = 10.0
#: The common-mode test: the model's corrections by the probes (the change of the variable that the
#: IMU did not explain) summed in buckets of CM_BUCKET_S over a window of CM_BUCKETS, less their
#: usual rate (the median of the last CM_BASE_BUCKETS buckets that left the window): beyond the
#: limit, an error no motion explains (a gust comes and goes within the window, a runaway does not);
#: not judged in severe air (CM_SEVERE_SPREAD).
CM_BUCKET_S = 1.0
CM_BUCKETS = 20
CM_BASE_BUCKETS = 120
#: The usual rate counts once it has learnt from this many buckets; in bumpy air the test waits
#: until this many have left the window (the air's spread over them).
CM_BASE_MIN = 20
CM_TURBULENCE_SIGMAS = 4.0
#: The wind model's corrections are its wind estimate's changes, which a gust takes back a few
#: seconds later: its window sums spread as this many independent buckets would, not 20. Fault-free
#: c172p:pitot flights, seeds 0-49: the largest 20 s sum of a flight is at most 10.4 times its
#: buckets' spread in moderate turbulence (at most 14.7 m/s), 11 times in light (11.6 m/s); 9
#: counts it as 12.
#: A triple-pitot runaway in moderate turbulence, seeds 0-49, judged with no wait: found on 31
#: flights of 50 counted as 16 (sessions 14-17), 46 as 12, 49 as 9; as kept (9, 16 in a turn, the
#: wait of CM_WIND_BASE_MIN), 47 (15 in session 17). The air is bumpy for judging the wind
#: model's airspeed (:func:`_bumpy`) from a bucket spread of 0.63 m/s in a straight window, 0.47 in
#: a turn and for learning its usual rate (0.28 for the five-state model's airspeed).
CM_WIND_SUM_BUCKETS = 9
#: ... and this many in a window in which its airflow turned (``WIND_CM_TURN_MAX`` in
#: :mod:`adsmon.core.wind`): a turn observes the wind across the airflow, which the speed alone
#: did not, and the wind's settling adds to the sum (fault-free moderate turbulence, seeds 50-149,
#: counted as 9: four flights, each judged in a turn of 41-98 deg, isolated their three pitots at
#: 16-22 m/s; as 12, two). 16 is the count of every window before session 18.
CM_WIND_TURN_SUM_BUCKETS = 16
#: ... and this many where it asks whether the air is calm enough to learn its usual rate from: the
#: count of every window before session 18, kept so that the rate learns in the air it did (a
#: stricter calm than the one it judges by).
CM_WIND_RATE_SUM_BUCKETS = 16
#: In bumpy air the wind model judges once this many buckets have left its window, not
#: CM_BASE_MIN: it learns its usual rate in calm air only, so the wait learns nothing, and it was
#: 52 s of a 60 s flight (a runaway begun at 15 s, summed to 24 m/s by 35 s against a limit of 18,
#: had gone out of the window when the test began; with no wait, still counted as 16, light
#: turbulence 39 -> 50 of 50 flights found). Ten let the wind's settling through the first turn
#: after its start leave the window (moderate turbulence, Table 1-3 seed 16: 15.1 m/s, an alarm,
#: when judged at once).
CM_WIND_BASE_MIN = 10
#: In bumpy air the wind model also sums its last this many buckets (the window and the latest
#: of those that left it) where its airflow kept its direction all that time, and judges that sum
#: as ``CM_WIND_LONG_SUM_BUCKETS`` independent buckets: a gust's wind comes back, so a longer sum
#: spreads little more than the window's, while a runaway's grows with it. Fault-free c172p:pitot
#: flights, light and moderate turbulence, seeds 0-49: such a straight 40 s sum reached at most
#: 10 times the buckets' spread as the test takes it, a straight 20 s one 9 (against a flight's
#: spread over the whole flight, as above, 20 s sums reach 10.4). A triple-pitot runaway in
#: moderate turbulence, flights right: seeds 0-49 47 -> 49 of 50, 50-99 45 -> 47, 100-149 47 ->
#: 47; no alarm on 650 fault-free turbulent flights (light and moderate seeds 0-249, severe
#: 0-149). Over a window that turned, a heading swept through the wind settles the wind estimate
#: one way for tens of seconds (a 75 deg turn over 40 s): judged there too (as 16), 5 and 3 of 100
#: fault-free moderate and light flights (seeds 50-149) raised an alarm.
CM_WIND_LONG_BUCKETS = 40
CM_WIND_LONG_SUM_BUCKETS = 11
#: Buckets that left the window spread beyond this (m/s; for the angles the wind across the
#: airflow) are severe air, where the test does not judge: a wind swinging one way for tens of
#: seconds sums like a runaway (campaign, 1 s buckets: moderate 1.4-2.7, severe 3.3-6.8, both
#: aircraft and the pitot-only model).
CM_SEVERE_SPREAD = 3.0
#: An independent witness of the model's error (the model's airspeed less the lift relation's:
#: the airspeed the vanes and the normal acceleration say) kept per bucket beside the
#: corrections, with the model's value. A witness that moved beyond the limit over the window is
#: a common error, in bumpy air too and without waiting for the usual rate (a gust moves the lift
#: as it moves the probes, a runaway of every pitot does not; and the corrections may not show
#: the runaway at all, when the accelerometer's bias state takes it): its change (its last
#: CM_WITNESS_ENDS buckets' mean less its first ones') beyond the limit, the way the model's
#: value moved and by at least CM_WITNESS_SHARE of that, and by CM_WITNESS_SIGMAS of its own
#: noise (the spread of the window's witness buckets about a line through them).
CM_WITNESS_ENDS = 3
CM_WITNESS_SHARE = 0.3
CM_WITNESS_SIGMAS = 4.0
#: Buckets of the window the witness must have read to be heard.
CM_WITNESS_MIN_BUCKETS = 15
#: Buckets the witness must have read for a suspicion (:func:`witness_suspects`).
CM_SUSPECT_MIN_BUCKETS = 6
#: What :func:`_common_mode` returns when the witness confirmed the common error (True: the sum).
CM_WITNESSED = 2
#: Probes isolated on the witness's word are held out until their median is within this share of
#: the limit of the witness's value (the model they would be judged against followed them, and
#: would take them back at once); the distance is smoothed by this gain per sample.
CM_HOLD_SHARE = 0.25
CM_HOLD_GAIN = 0.02
#: ... or until the witness has not been read for this long (s): the lift fit, which does not
#: learn while they are held out, is then stale, and nothing could release them.
CM_HOLD_STALE_S = 30.0
#: While no probe of a variable is healthy and its witness was read within this long (s), the
#: value given is the model's (fed by the witness), not the isolated probes' median.
CM_SYNTHETIC_FRESH_S = 2.0
# The witness's state per variable: the buckets' means of the witness and of the value, then the
# open bucket's sums and count, the time it was last read, and whether it suspects a common error
# (judged when a bucket closes: :func:`witness_suspects`).
W_SUM, W_VALUE_SUM, W_COUNT, W_LAST, W_SUSPECT = (
    2 * CM_BUCKETS,
    2 * CM_BUCKETS + 1,
    2 * CM_BUCKETS + 2,
    2 * CM_BUCKETS + 3,
    2 * CM_BUCKETS + 4,
)
W_N = 2 * CM_BUCKETS + 5
#: A dispute of every probe is settled by the IMU (issue 11: two pitots drifting together, which
#: the model followed, got the healthy third isolated; it applies as well to one probe against the
#: others). Each probe's held reading is its reading less the IMU's own prediction (the model's,
#: less every correction the probes made since the held readings started: :func:`note_corrections`;
#: the IMU biases the updates taught it stay in, so a long dispute's prediction follows the
#: majority a little), smoothed over HELD_TAU_S (s); its movement, that reading less its mean
#: over the oldest of its last HELD_BUCKETS buckets of CM_BUCKET_S when the dispute began (5.5-6.5 s
#: before). A probe that moved at most HELD_STAY_SHARE of the most any probe moved held its course
#: with the aircraft's motion; those that moved beyond HELD_MOVE_SIGMAS standard deviations of
#: their noise in a movement went off it. In calm air only: the process-noise gain at most
#: CALM_Q_GAIN (in turbulence and gust fronts the air moves every probe off the IMU's prediction
#: and a fault can cancel a gust) and the corrections' buckets not bumpy
#: (:func:`_bumpy`; the gain does not adapt during a dispute). Air that changes smoothly without
#: an acceleration (wind shear in a climb) looks like a drift to it. The wind model's own
#: prediction is the wind held (session 17): it flags when that is not to be trusted
#: (``HV_TURNED``) and asks a verdict to hold a while before it counts (``HV_CONFIRM_S``). The
#: five-state model's airspeed is judged so in a dispute of some probes as well (``HV_SOME``,
#: session 22): of two pitots drifting together the noisier can be in no dispute while the quieter
#: is, and it then steered the model alone, away from the healthy third (B747 seed 45); the
#: verdict, where it names the probes that held, settles it before a probe in no dispute does.
HELD_BUCKETS = 6
HELD_TAU_S = 0.5
HELD_STAY_SHARE = 0.5
HELD_MOVE_SIGMAS = 3.0
#: The variables so settled (bits): the airspeed, whose prediction integrates the longitudinal
#: acceleration. The angles' prediction drifts (1 deg in 6 s in a c172p's climb-out, through the
#: gravity and attitude terms), so that a vane's 3 % bias cancelled the drift and looked the one
#: that held its course (3 of 50 take-offs); the lift relation is their witness instead.
HELD_VARIABLES = 0b001
# Per probe (mon[36]): the closed buckets' mean held readings, then the open bucket's sum and
# count, the smoothed held reading, and the reference of the dispute under way (the oldest bucket
# kept when it began: what the probe read before it, where a slow drift had barely started).
H_SUM, H_COUNT, H_NOW, H_REF = HELD_BUCKETS, HELD_BUCKETS + 1, HELD_BUCKETS + 2, HELD_BUCKETS + 3
H_N = HELD_BUCKETS + 4
# Per variable (mon[37]): the corrections summed since the held readings started (new windows, a
# filter reset), the open bucket's start, buckets closed, 1.0 once the model notes its corrections
# (the five-state model's airspeed, the wind model's), 1.0 while every probe is in a dispute (two
# or more where ``HV_SOME``), and when that dispute began (s); 1.0 while the model says its held
# prediction is not to be trusted (the wind model: the airflow turned since the dispute's
# reference); the verdict under way and since when (s), how long a verdict must hold before it
# counts (the model's, s), when a verdict was last judged (s), when the dispute began to wait (s;
# NaN: it has not, see LONE_WAIT_MAX_S), and 1.0 where the model's held prediction is the IMU's own
# (the five-state model's airspeed): it judges a dispute of some probes as well, not only of all,
# and a dispute waits for its verdict in calm air (session 22).
HV_CHAIN, HV_START, HV_CLOSED, HV_NOTED, HV_DISPUTE, HV_SINCE, HV_TURNED = 0, 1, 2, 3, 4, 5, 6
HV_VERDICT, HV_VERDICT_SINCE, HV_CONFIRM_S, HV_VERDICT_SEEN, HV_WAIT_START, HV_SOME = 7, 8, 9, 10, 11, 12
#: A dispute waits, a while, in a turn (session 21). Where the held prediction settles nothing
#: because the model says it is not to be trusted (the wind model: the airflow turned since the
#: dispute's reference, ``HV_TURNED``), and one probe is alone against two or more that do not
#: disagree with each other, parted from them slowly (by more than HELD_MOVE_SIGMAS of its noise
#: in a movement since the oldest of the HELD_BUCKETS buckets kept, 5.5-6.5 s ago, less than
#: LONE_JUMP_SHARE of that since the second newest, 1.5-2.5 s ago), no probe of the dispute is
#: isolated on its MSE, for at most LONE_WAIT_MAX_S (s) a dispute. The wind estimate follows a slow
#: change and a turn moves every pitot off it for a while: their MSEs then say little of who is
#: wrong (the ArduPilot SITL flight isolated a healthy pitot as its airflow turned, on 6 of 30
#: injected single drifts). A jump (a bias) is not the wind's doing: the MSEs judge it at once
#: while it is within the last 2 s; one they take longer to find (a 1 % bias in noise) may wait.
#: Waits of 5, 10 and 15 s gave the same rows.
#: On the five-state model's airspeed (``HV_SOME``) a dispute waits as well where the IMU's verdict
#: judges (in calm air) but has named nobody yet, and every probe read has its reference, for a
#: probe odd one out of others that agree (it disagrees with one of them or more: a quiet pair
#: apart, a noisier third between them), parted from them at any pace (the verdict judges a jump at
#: once). Two pitots drifting together: the IMU's prediction erred by 0.02-0.05 m/s^2 on B747 world
#: seeds 21, 25 and 41 (the bias estimate and the scale errors), so the healthy pitot's held
#: movement was at first as large as the pair's, while the model, which followed the pair, raised
#: its MSE first (c172p seed 28: -0.23 against +0.25 m/s when it was isolated). The wind's verdict
#: needs 1 s to count (``HV_CONFIRM_S``): waiting for it delayed every bias by 1 s and changed no
#: count, so the wind model does not.
LONE_JUMP_SHARE = 0.7
LONE_WAIT_MAX_S = 5.0
#: A verdict holds only while it is judged: one not judged for longer than this (s; judging paused
#: while the phase was ending, say) starts its ``HV_CONFIRM_S`` again, for what it held before the
#: pause says nothing of after. Above two intervals of a 1 Hz pitot's readings, with jitter.
VERDICT_PAUSE_S = 2.5
#: Where every vane is in a dispute in moving air (a pair oscillating or running away in phase
#: against the third: the model followed the pair and the healthy vane's MSE rose first), alpha
#: coasts on the IMU and the lift relation, which no vane feeds, for at most COAST_S (s) from the
#: dispute's start: long enough to judge a pair (0.4-1.2 s in moderate turbulence), short of the
#: drift a long coast brings (19 deg in 26 s on a c172p whose oscillating pair was readmitted).
#: Only for the variables the model measures otherwise (``witnessed``: the five-state model's
#: alpha while its lift fit is ready), three vanes or more, two of them healthy at least, and not
#: in calm air, where the MSE weights settle it (a biased vane on a take-off looked the one that
#: held).
COAST_S = 3.0


@njit(cache=True, error_model="numpy")
def event(evb, t, kind, var, probe_col, mse, thr, detail):
    """Append an event to the buffers ``evb`` = (t, kind, variable, probe column, MSE, threshold,
    detail code, count)."""
    ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_detail, ev_n = evb
    i = ev_n[0]
    ev_t[i] = t
    ev_kind[i] = kind
    ev_var[i] = var
    ev_probe[i] = probe_col
    ev_mse[i] = mse
    ev_thr[i] = thr
    ev_detail[i] = detail
    ev_n[0] = i + 1


@njit(cache=True, error_model="numpy")
def note_fresh(last_fresh, j, t):
    """Probe j read at ``t``: ``last_fresh[j] = [t, mean interval]`` (an exponential average)."""
    prev = last_fresh[j, 0]
    if math.isfinite(prev):
        d = t - prev
        interval = last_fresh[j, 1]
        last_fresh[j, 1] = d if math.isnan(interval) else 0.9 * interval + 0.1 * d
    last_fresh[j, 0] = t


@njit(cache=True, error_model="numpy")
def is_silent(last_fresh, j, t, silent_s):
    """No reading of probe j for ``silent_s`` or five of its usual intervals, whichever is longer
    (a 1 Hz airspeed topic is not silent after a second); five times ``silent_s`` while its rate
    is not known yet (one reading so far)."""
    interval = last_fresh[j, 1]
    if interval != interval:
        limit = SILENT_INTERVALS * silent_s
    else:
        limit = max(silent_s, SILENT_INTERVALS * interval)
    return t - last_fresh[j, 0] > limit


@njit(cache=True, error_model="numpy")
def take_air_and_attitude(k, t, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, last_z, counts):
    """The readings of step ``k``: ``valid[j]`` for each fresh, finite probe (noted fresh, kept in
    ``last_z``), the attitude taken into ``last_att`` if fresh and finite; non-finite ones counted
    as rejected. Returns ``(n_valid, att_ok, rejected)``."""
    rejected = False
    n_valid = 0
    for j in range(valid.shape[0]):
        valid[j] = False
        if z_fresh[k, j]:
            if math.isfinite(z[k, j]):
                valid[j] = True
                n_valid += 1
                last_z[j] = z[k, j]
                note_fresh(last_fresh, j, t)
            else:
                counts[C_REJECTED_AIR] += 1
                rejected = True
    att_ok = False
    if att_fresh[k]:
        if math.isfinite(att[k, 0]) and math.isfinite(att[k, 1]):
            att_ok = True
            last_att[0] = att[k, 0]
            last_att[1] = att[k, 1]
            counts[C_ATTITUDE_USED] += 1
        else:
            counts[C_REJECTED_ATTITUDE] += 1
            rejected = True
    return n_valid, att_ok, rejected


@njit(cache=True, error_model="numpy")
def note_rejected(t, scal, evb):
    """A ``rejected_input`` event, at most one per ``REJECT_EVENT_SPACING_S`` (``scal[2]``: the last)."""
    if not (t - scal[2] < REJECT_EVENT_SPACING_S):
        event(evb, t, EV_REJECTED_INPUT, -1, 0, np.nan, np.nan, D_NONE)
        scal[2] = t


@njit(cache=True, error_model="numpy")
def reset_window(mon, j):
    """Empty probe j's MSE window (a decision then needs a full window of new readings)."""
    ring_pos, ring_cnt, ring_sum, ring_pushes, below_since = mon[1], mon[2], mon[3], mon[4], mon[6]
    ring_cnt[j] = 0
    ring_pos[j] = 0
    ring_sum[j] = 0.0
    ring_pushes[j] = 0
    below_since[j] = np.nan


@njit(cache=True, error_model="numpy")
def restart_windows(mon, prm, t):
    """After a data gap or a new monitored phase: every window empty, silence counted from ``t``,
    and each probe's window fitted to its rate: ``window`` samples, or fewer where they would last
    longer than ``window_s`` (never fewer than ``MIN_WINDOW_SAMPLES``)."""
    last_fresh = mon[8]
    window, window_cfg, window_s = prm[1], prm[9], prm[10]
    restart_held(mon)
    for j in range(mon[2].shape[0]):
        reset_window(mon, j)
        if math.isfinite(last_fresh[j, 0]):
            last_fresh[j, 0] = t
        w = window_cfg[j]
        interval = last_fresh[j, 1]
        if window_s[j] > 0.0 and interval > 0.0:
            w = min(w, max(MIN_WINDOW_SAMPLES, int(round(window_s[j] / interval))))
        window[j] = w


@njit(cache=True, error_model="numpy")
def restart_calibration(mon):
    """Forget the pair statistics and single-probe noise (a new monitored phase: on the ground the
    probes' noise is not the noise in flight)."""
    pair_n, e2_n, cm = mon[12], mon[11], mon[32]
    pair_n[:, :] = 0
    e2_n[:] = 0
    cm[:, 0] = np.nan
    cm[:, 2] = 0.0
    cm[:, 3] = 0.0
    cm[:, 6] = 0.0
    cm[:, 7] = 0.0
    cm[:, 8] = 0.0
    mon[17][:] = np.nan  # no probes held out on a witness's word of the phase before
    mon[18][:] = np.nan
    mon[35][:, W_LAST] = np.nan
    mon[35][:, W_SUSPECT] = 0.0


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def push(ring, ring_pos, ring_cnt, ring_sum, ring_pushes, window, j, value):
    """Add one squared innovation to probe j's window, O(1); exact re-sum once per window length."""
    w = window[j]
    pos = ring_pos[j]
    if ring_cnt[j] < w:
        ring_cnt[j] += 1
        ring_sum[j] += value
    else:
        ring_sum[j] += value - ring[j, pos]
    ring[j, pos] = value
    ring_pos[j] = (pos + 1) % w
    ring_pushes[j] += 1
    if ring_pushes[j] >= w:
        # Subtracting old values drifts; re-adding the window bounds the error.
        s = 0.0
        for i in range(ring_cnt[j]):
            s += ring[j, i]
        ring_sum[j] = s
        ring_pushes[j] = 0
    if ring_sum[j] < 0.0:
        ring_sum[j] = 0.0


@njit(cache=True, error_model="numpy")
def next_health(isolated, below_since, mse, threshold, window_full, t, hysteresis, hold_s):
    """Isolation / re-admission decision for one probe (eq. 29 against T, with hysteresis).

    Returns ``(isolated, below_since, event)`` with event -1 (none), ``EV_ISOLATED`` or
    ``EV_READMITTED``. Decisions are made only on a full window.
    """
    if not window_full:
        return isolated, below_since, -1
    if not isolated:
        if mse > threshold:
            return True, np.nan, EV_ISOLATED
        return False, np.nan, -1
    if mse < hysteresis * threshold:
        if math.isnan(below_since):
            below_since = t
        if t - below_since >= hold_s:
            return False, np.nan, EV_READMITTED
        return True, below_since, -1
    return True, np.nan, -1


@njit(cache=True, error_model="numpy")
def update_lost(var_of_probe, n_per_var, isolated, lost, t, evb):
    """``variable_lost`` when every probe of a variable is out, ``variable_restored`` when one is back."""
    for v in range(3):
        if n_per_var[v] == 0:
            continue
        all_out = True
        for j in range(var_of_probe.shape[0]):
            if var_of_probe[j] == v and not isolated[j]:
                all_out = False
        if all_out != lost[v]:
            lost[v] = all_out
            kind = EV_VARIABLE_LOST if all_out else EV_VARIABLE_RESTORED
            event(evb, t, kind, v, -1, np.nan, np.nan, D_NONE)


@njit(cache=True, error_model="numpy")
def columns(v, var_of_probe, cols, ncols):
    """Variable v's probe columns ``cols[:m]`` and ``m`` (found once, kept in the state)."""
    if ncols[v] < 0:
        m = 0
        for j in range(var_of_probe.shape[0]):
            if var_of_probe[j] == v:
                cols[v, m] = j
                m += 1
        ncols[v] = m
    return cols[v], ncols[v]


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _update_pairs(
    cols,
    m,
    z_k,
    valid,
    window,
    isolated,
    pair_n,
    pair_m,
    pair_v,
    pair_dis,
    pair_w,
    last_fresh,
    r_eff,
    calibrating,
):
    """Pair statistics of one variable's probes read together this step, and each healthy pair's
    disagreement ``pair_dis``: the squared deviation from the pair's usual offset over the sum of the
    two noise variances, averaged over a window (about 1 when they agree), or the windowed mean
    deviation's z-score scaled so that ``MEAN_DISAGREE_Z`` reads as ``DISAGREE``, whichever is larger
    (``pair_w`` (2, n, n) keeps the two averages). While ``calibrating``
    the offset and variance are plain running means; after it they learn slowly
    (``NOISE_TAU_S``) and only while the pair agrees (``CALM_DISAGREE``). Returns the largest
    disagreement among the healthy pairs read (NaN when none was)."""
    spread, n_spread = 0.0, 0
    for p in range(m):
        i = cols[p]
        if not valid[i] or isolated[i]:
            continue
        for q in range(p + 1, m):
            j = cols[q]
            if not valid[j] or isolated[j]:
                continue
            d = z_k[i] - z_k[j]
            c = pair_n[i, j]
            if c == 0:
                pair_m[i, j] = d
                pair_v[i, j] = 0.0
                pair_dis[i, j] = 1.0
                pair_w[0, i, j] = 1.0
                pair_w[1, i, j] = 0.0
                pair_n[i, j] = 1
                continue
            dev = d - pair_m[i, j]
            scale = r_eff[i] + r_eff[j]
            c += 1
            pair_n[i, j] = c
            g = 1.0 / min(c, window[i])
            pair_w[0, i, j] += g * (dev * dev / scale - pair_w[0, i, j])
            pair_w[1, i, j] += g * (dev - pair_w[1, i, j])
            z2 = pair_w[1, i, j] * pair_w[1, i, j] / (scale * g)  # the mean's variance is at most scale g
            pair_dis[i, j] = max(pair_w[0, i, j], DISAGREE * z2 / (MEAN_DISAGREE_Z * MEAN_DISAGREE_Z))
            spread = max(spread, pair_dis[i, j])
            n_spread += 1
            if c <= window[i]:
                a = 1.0 / c
            else:
                if calibrating:
                    a = 1.0 / c
                elif pair_dis[i, j] < CALM_DISAGREE:
                    interval = last_fresh[i, 1]
                    a = max(1.0 / c, interval / NOISE_TAU_S) if interval == interval else 1.0 / c
                else:
                    continue
                limit = NOISE_CLIP_SIGMA * math.sqrt(max(pair_v[i, j], scale * 1e-4))
                if dev > limit:
                    dev = limit
                elif dev < -limit:
                    dev = -limit
            incr = a * dev
            pair_m[i, j] += incr
            pair_v[i, j] = (1.0 - a) * (pair_v[i, j] + dev * incr)
    return spread if n_spread > 0 else np.nan


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _pair_var(pair_n, pair_v, i, j):
    """Variance of z_i - z_j (NaN while fewer than 2 samples)."""
    a, b = (i, j) if i < j else (j, i)
    return pair_v[a, b] if pair_n[a, b] >= 2 else np.nan


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _noise_estimate(cols, m, j, pair_n, pair_v, scratch):
    """Probe j's noise variance from its variable's pair statistics (NaN while not known)."""
    if m == 2:
        i = cols[0] if cols[1] == j else cols[1]
        return 0.5 * _pair_var(pair_n, pair_v, i, j)
    k = 0
    for p in range(m):
        a = cols[p]
        if a == j:
            continue
        for q in range(p + 1, m):
            b = cols[q]
            if b == j:
                continue
            s = 0.5 * (_pair_var(pair_n, pair_v, j, a) + _pair_var(pair_n, pair_v, j, b) - pair_v[a, b])
            if pair_n[a, b] >= 2 and math.isfinite(s):
                scratch[k] = s
                k += 1
    if k == 0:
        return np.nan
    return median(scratch, k)


@njit(cache=True, error_model="numpy")
def _disputed(j, cols, m, isolated, valid, pair_n, pair_dis, window):
    """Probe j disagrees with another healthy probe read this step (a full window of their pair)."""
    for p in range(m):
        a = cols[p]
        if a == j or isolated[a] or not valid[a]:
            continue
        if _pair_disagrees(a, j, pair_n, pair_dis, window):
            return True
    return False


@njit(cache=True, error_model="numpy")
def median(values, n):
    """Median of ``values[:n]``, sorted in place (insertion sort: a handful of probes, no allocation)."""
    s = values
    for i in range(1, n):
        key = s[i]
        j = i - 1
        while j >= 0 and s[j] > key:
            s[j + 1] = s[j]
            j -= 1
        s[j + 1] = key
    if n % 2 == 1:
        return s[n // 2]
    return 0.5 * (s[n // 2 - 1] + s[n // 2])


@njit(cache=True, error_model="numpy")
def _sample_variance(values, n):
    """Sample variance of ``values[:n]`` (n - 1 in the denominator, at least 1)."""
    mean, sq = 0.0, 0.0
    for b in range(n):
        mean += values[b]
    mean /= n
    for b in range(n):
        sq += (values[b] - mean) ** 2
    return sq / max(n - 1, 1)


@njit(cache=True, error_model="numpy")
def _common_mode(
    v,
    tk,
    correction,
    buckets,
    cm,
    base,
    limit,
    imu_driven,
    witness,
    value,
    wit,
    turned=False,
    long_straight=False,
):
    """Add a correction of variable v's model (SI); True when the corrections of the last
    ``CM_BUCKETS`` buckets (or, see ``long_straight``, ``CM_WIND_LONG_BUCKETS``), beyond their
    usual rate, sum beyond ``limit``.

    The usual rate (an IMU bias the filter has not learnt, a model error) is the median of the
    last ``CM_BASE_BUCKETS`` buckets that left the window, so a new common error cannot teach it
    before it is judged. In turbulence (buckets spread about their mean; a runaway's are steady)
    the limit grows with that spread (``CM_TURBULENCE_SIGMAS`` times what 20 independent buckets
    would sum to), and the test waits for the usual rate. Unless ``imu_driven`` (the wind model)
    the rate learns in calm air only, the window's buckets count as ``CM_WIND_SUM_BUCKETS``
    independent ones (the corrections are the wind's changes, which a gust takes back), and the
    wait is ``CM_WIND_BASE_MIN`` buckets; ``turned`` (its airflow turned within the window):
    ``CM_WIND_TURN_SUM_BUCKETS`` instead; ``long_straight`` (its airflow kept its direction over
    the last ``CM_WIND_LONG_BUCKETS`` s): in bumpy air that many buckets' sum is judged too
    (``CM_WIND_LONG_SUM_BUCKETS``). In severe air (the buckets that left the window spread
    beyond ``CM_SEVERE_SPREAD``; for the wind model, the window's own until ``CM_BASE_MIN`` have
    left it) it does not judge, until calmer buckets have replaced them (up to
    ``CM_BASE_BUCKETS`` of them).

    ``witness``: the step's independent measure of the model's error in the variable (SI; NaN:
    none), kept per bucket with the model's ``value`` at the same steps in ``wit`` (3, ``W_N``:
    the buckets' mean witness, their mean value, then the open bucket's sums and count, and the
    time it was last read, which :func:`common_mode` keeps); a witness that moved beyond ``limit``
    over the window the way the value did (:func:`_witnessed`) is a common error whatever the
    air's spread, unless the air is severe.
    """
    if cm[v, 0] != cm[v, 0] or tk - cm[v, 0] > 2.0 * CM_BUCKETS * CM_BUCKET_S or tk < cm[v, 0]:
        buckets[v, :] = 0.0
        cm[v, 0] = tk
        cm[v, 1] = 0.0
        cm[v, 4] = 0.0
        wit[v, : 2 * CM_BUCKETS] = np.nan
        wit[v, W_SUM : W_COUNT + 1] = 0.0
        wit[v, W_SUSPECT] = 0.0
    closed_any = False
    while tk - cm[v, 0] >= CM_BUCKET_S:
        closed_any = True
        n_closed = int(cm[v, 1])
        i = n_closed % CM_BUCKETS
        if n_closed >= CM_BUCKETS:
            n_base = int(cm[v, 3])
            base[v, n_base % CM_BASE_BUCKETS] = buckets[v, i]
            cm[v, 3] = n_base + 1
            # The usual rate: the median of the buckets that left the window (a gust front's bucket
            # is an outlier there, not a rate). Always where the model integrates the IMU, whose
            # bias and scale errors leave steady rates; the wind model learns it in calm air only
            # (a pitot's scale error as the speed changes, a wind changing with height: ALFA's
            # runaways were found sooner with it). In bumpy air its buckets stay one way for a
            # while as its wind settles, or as a runaway gets under way, and a rate learnt from
            # that was later taken off as if usual (c172p:pitot light turbulence seed 40 isolated
            # its three healthy pitots so).
            if imu_driven or not _bumpy(_spread_sum(v, cm, CM_WIND_RATE_SUM_BUCKETS), limit):
                n_rate = int(cm[v, 7])
                base[v, CM_BASE_BUCKETS + n_rate % CM_BASE_BUCKETS] = buckets[v, i]
                cm[v, 7] = n_rate + 1
                m = min(n_rate + 1, CM_BASE_BUCKETS)
                cm[v, 2] = median(base[v, CM_BASE_BUCKETS : CM_BASE_BUCKETS + m].copy(), m)
        buckets[v, i] = cm[v, 4]
        cm[v, 4] = 0.0
        n_wit = wit[v, W_COUNT]
        wit[v, i] = wit[v, W_SUM] / n_wit if n_wit > 0.0 else np.nan
        wit[v, CM_BUCKETS + i] = wit[v, W_VALUE_SUM] / n_wit if n_wit > 0.0 else np.nan
        wit[v, W_SUM : W_COUNT + 1] = 0.0
        cm[v, 1] = n_closed + 1
        cm[v, 0] += CM_BUCKET_S
        # The buckets' spread about their mean over the window: turbulence, not a steady runaway.
        cm[v, 6] = _sample_variance(buckets[v], min(n_closed + 1, CM_BUCKETS))
        n_base = min(int(cm[v, 3]), CM_BASE_BUCKETS)
        if n_base >= CM_BASE_MIN:
            # 20 buckets are a noisy measure of the air's spread: the longer history steadies it.
            cm[v, 8] = _sample_variance(base[v], n_base)
            cm[v, 6] = max(cm[v, 6], cm[v, 8])
    if closed_any:
        # What the witness suspects changes only with its closed buckets.
        suspects = _witnessed(v, wit, int(cm[v, 1]), 0.25 * limit, CM_SUSPECT_MIN_BUCKETS)
        wit[v, W_SUSPECT] = 1.0 if suspects else 0.0
    cm[v, 4] += correction
    if witness == witness and value == value:
        wit[v, W_SUM] += witness
        wit[v, W_VALUE_SUM] += value
        wit[v, W_COUNT] += 1.0
    if cm[v, 1] < CM_BUCKETS:
        return False
    # Severe air (told by the buckets that left the window: a runaway's onset spreads the window's
    # own; by the window's, for the wind model, until CM_BASE_MIN have left it, as it judges
    # sooner and its runaways are slow): its slow swings sum like a common error.
    few_left = not imu_driven and cm[v, 3] < CM_BASE_MIN
    if (cm[v, 6] if few_left else cm[v, 8]) > CM_SEVERE_SPREAD * CM_SEVERE_SPREAD:
        return False
    # The witness judges outside severe air, told here by the window's own buckets too (the
    # buckets that left it are too few early in a flight): a relation fitted over 30 s does not
    # follow the speed swings of severe air, and sees a share of them.
    calm_enough = cm[v, 6] <= CM_SEVERE_SPREAD * CM_SEVERE_SPREAD
    if calm_enough and _witnessed(v, wit, int(cm[v, 1]), limit, CM_WITNESS_MIN_BUCKETS):
        return CM_WITNESSED
    turbulence = _turbulence_limit(v, cm, imu_driven, turned)
    if cm[v, 3] < (CM_BASE_MIN if imu_driven else CM_WIND_BASE_MIN) and _bumpy(turbulence, limit):
        return False  # judge once that many buckets have left the window (the air's spread)
    total = _window_total(v, buckets, cm, cm[v, 4], (tk - cm[v, 0]) / CM_BUCKET_S)
    if _beyond(total, limit, turbulence):
        return True
    # Bumpy air, the wind model flying straight: over a longer window a runaway sums more, a gust
    # no more. (That many closed since the window last started: the buckets that left it then
    # follow on from it.)
    if long_straight and _bumpy(turbulence, limit) and cm[v, 1] >= CM_WIND_LONG_BUCKETS:
        long_total = _long_window_total(v, base, cm, total, CM_WIND_LONG_BUCKETS)
        return _beyond(long_total, limit, _spread_sum(v, cm, CM_WIND_LONG_SUM_BUCKETS))
    return False


@njit(cache=True, error_model="numpy")
def _witnessed(v, wit, n_closed, limit, min_buckets):
    """Whether variable v's witness (``wit``, see :func:`_common_mode`) says the model's value is
    off by a common error: over the window's closed buckets (``n_closed`` of them so far, the
    last ``CM_BUCKETS``, at least ``min_buckets`` read by the witness) it moved beyond ``limit``,
    the way the value moved and by at least ``CM_WITNESS_SHARE`` of it (the value moved and the
    witness did not see it; a relation off its fit when the true value moves far sees less than
    that, or the other way), and by ``CM_WITNESS_SIGMAS`` of its own noise (the standard error of
    the difference of two means of ``CM_WITNESS_ENDS`` buckets, each as noisy as the buckets
    spread about their line)."""
    n_window = min(n_closed, CM_BUCKETS)
    start = n_closed % CM_BUCKETS if n_closed >= CM_BUCKETS else 0
    n = 0
    swx = swxx = swy = swxy = 0.0
    first_sum = last_sum = first_value = last_value = 0.0
    first_n = last_n = 0
    for b in range(n_window):
        y = wit[v, (start + b) % CM_BUCKETS]
        if y != y:
            continue
        n += 1
        swx += b
        swxx += b * b
        swy += y
        swxy += b * y
        value = wit[v, CM_BUCKETS + (start + b) % CM_BUCKETS]
        if b < CM_WITNESS_ENDS:
            first_sum += y
            first_value += value
            first_n += 1
        elif b >= n_window - CM_WITNESS_ENDS:
            last_sum += y
            last_value += value
            last_n += 1
    if n < max(min_buckets, 3) or first_n == 0 or last_n == 0:
        return False
    change = last_sum / last_n - first_sum / first_n
    moved = last_value / last_n - first_value / first_n
    if not (abs(change) > limit and change * moved > 0.0 and abs(change) >= CM_WITNESS_SHARE * abs(moved)):
        return False
    sxx = swxx - swx * swx / n
    slope = (swxy - swx * swy / n) / sxx
    mean_y, mean_x = swy / n, swx / n
    sq = 0.0
    for b in range(n_window):
        y = wit[v, (start + b) % CM_BUCKETS]
        if y == y:
            sq += (y - mean_y - slope * (b - mean_x)) ** 2
    spread = math.sqrt(sq / (n - 2))
    return abs(change) >= CM_WITNESS_SIGMAS * spread * math.sqrt(1.0 / first_n + 1.0 / last_n)


@njit(cache=True, error_model="numpy")
def witness_suspects(mon, v):
    """Whether variable v's witness, over the window's buckets so far, has already moved a quarter
    of the way to confirming a common error (:func:`_witnessed` at a quarter of the limit, from
    ``CM_SUSPECT_MIN_BUCKETS`` buckets, judged by :func:`_common_mode` as each bucket closes), or
    its probes are held out on its word: the relation behind the witness must not learn the error
    it is about to confirm, or has confirmed (a runaway it learnt would no longer show)."""
    return held_out(mon, v) or mon[35][v, W_SUSPECT] == 1.0


@njit(cache=True, error_model="numpy")
def _bumpy(turbulence, limit):
    """Air bumpy enough for the common-mode test to wait for the usual rate: the window's spread
    (``turbulence``, :func:`_turbulence_limit`) beyond half the variable's limit."""
    return turbulence > 0.5 * limit


@njit(cache=True, error_model="numpy")
def _beyond(total, limit, turbulence):
    """A window's ``total`` (:func:`_window_total`) beyond the variable's limit and the air's spread."""
    return abs(total) > max(limit, turbulence)


@njit(cache=True, error_model="numpy")
def _turbulence_limit(v, cm, imu_driven, turned=False):
    """What variable v's window would sum to in the air's spread: ``CM_TURBULENCE_SIGMAS`` times
    that of ``CM_BUCKETS`` independent buckets (``CM_WIND_SUM_BUCKETS`` for the wind model, not
    ``imu_driven``, whose corrections a gust takes back; ``CM_WIND_TURN_SUM_BUCKETS`` where its
    airflow ``turned`` in the window)."""
    if imu_driven:
        return _spread_sum(v, cm, CM_BUCKETS)
    return _spread_sum(v, cm, CM_WIND_TURN_SUM_BUCKETS if turned else CM_WIND_SUM_BUCKETS)


@njit(cache=True, error_model="numpy")
def _spread_sum(v, cm, n_sum):
    """``CM_TURBULENCE_SIGMAS`` times what ``n_sum`` independent buckets of variable v's window
    spread would sum to (SI)."""
    return CM_TURBULENCE_SIGMAS * math.sqrt(cm[v, 6] * n_sum)


@njit(cache=True, error_model="numpy")
def _usual_rate(v, cm):
    """Variable v's usual rate per bucket (SI), none until it has learnt from ``CM_BASE_MIN``
    buckets (for the wind model, which learns it in calm air only, that can be long after
    ``CM_BASE_MIN`` buckets have left the window)."""
    return cm[v, 2] if cm[v, 7] >= CM_BASE_MIN else 0.0


@njit(cache=True, error_model="numpy")
def _window_total(v, buckets, cm, open_sum, open_buckets):
    """Variable v's closed buckets plus ``open_sum`` (the open bucket's, ``open_buckets`` of a
    bucket long), less the usual rate over them (:func:`_usual_rate`)."""
    rate = _usual_rate(v, cm)
    total = open_sum - rate * (CM_BUCKETS + open_buckets)
    for b in range(CM_BUCKETS):
        total += buckets[v, b]
    return total


@njit(cache=True, error_model="numpy")
def _long_window_total(v, base, cm, window_total, n_long):
    """Variable v's ``window_total`` (:func:`_window_total`) plus the latest ``n_long -
    CM_BUCKETS`` buckets that left the window, each less the usual rate: the sum of the last
    ``n_long`` buckets (SI). The caller checks that that many closed since the window started."""
    rate = _usual_rate(v, cm)
    n_base = int(cm[v, 3])
    total = window_total
    for i in range(1, n_long - CM_BUCKETS + 1):
        total += base[v, (n_base - i) % CM_BASE_BUCKETS] - rate
    return total


@njit(cache=True, error_model="numpy")
def note_corrections(mon, correction_v):
    """Add one step's corrections to the sums behind the held readings (:func:`_held_track`).

    Parameters
    ----------
    mon : tuple
        :class:`MonitorState` arrays.
    correction_v : ndarray, shape (3,)
        What the step's measurement updates and restarts changed in each variable beyond the
        model's prediction from the IMU (SI; NaN: nothing). Only the variables of
        ``HELD_VARIABLES`` are kept. A model that never calls this gets no dispute settled by held
        readings. The wind model calls it with the airspeed its wind updates added: taken off,
        its prediction is the wind held (while the airflow keeps its direction: ``HV_TURNED``).
    """
    held_v = mon[37]
    for v in range(3):
        if HELD_VARIABLES & (1 << v):
            if math.isfinite(correction_v[v]):
                held_v[v, HV_CHAIN] += correction_v[v]
            held_v[v, HV_NOTED] = 1.0


@njit(cache=True, error_model="numpy")
def _clear_held_probe(held_p, j):
    """Probe column j's held readings: no bucket closed, the open one empty, no reference."""
    held_p[j, :] = np.nan
    held_p[j, H_SUM] = 0.0
    held_p[j, H_COUNT] = 0.0


@njit(cache=True, error_model="numpy")
def _end_dispute(held_v, v):
    """Variable v's dispute (of every probe; of some where ``HV_SOME``) is over: its verdict and its
    wait with it."""
    held_v[v, HV_DISPUTE] = 0.0
    held_v[v, HV_VERDICT] = 0.0
    held_v[v, HV_WAIT_START] = np.nan


@njit(cache=True, error_model="numpy")
def restart_held(mon):
    """Every held reading starts again (new windows, a filter reset: the model's prediction jumped
    by what no correction carried, or its IMU biases were reset)."""
    held_v = mon[37]
    for v in range(3):
        held_v[v, HV_CHAIN] = 0.0
        held_v[v, HV_START] = np.nan
        held_v[v, HV_CLOSED] = 0.0
        _end_dispute(held_v, v)
    for j in range(mon[36].shape[0]):
        _clear_held_probe(mon[36], j)


@njit(cache=True, error_model="numpy")
def _held_track(v, tk, cols, n_v, z_k, valid, pred, mon):
    """Keep variable v's held readings at step time ``tk`` (s).

    Each probe's reading ``z_k[j]`` less the IMU's own prediction (the model's ``pred`` less the
    corrections summed since the held readings started, SI), smoothed over ``HELD_TAU_S`` and in
    buckets of ``CM_BUCKET_S`` (the last ``HELD_BUCKETS`` kept). ``cols[:n_v]``: the variable's
    probe columns; ``valid``: read this step.
    """
    held_p, held_v, last_fresh = mon[36], mon[37], mon[8]
    if held_v[v, HV_NOTED] != 1.0:
        return
    start = held_v[v, HV_START]
    if start != start or tk < start or tk - start > 2.0 * HELD_BUCKETS * CM_BUCKET_S:
        held_v[v, HV_START] = tk
        held_v[v, HV_CLOSED] = 0.0
        _end_dispute(held_v, v)
        for p in range(n_v):
            _clear_held_probe(held_p, cols[p])
    while tk - held_v[v, HV_START] >= CM_BUCKET_S:
        i = int(held_v[v, HV_CLOSED]) % HELD_BUCKETS
        for p in range(n_v):
            j = cols[p]
            n = held_p[j, H_COUNT]
            held_p[j, i] = held_p[j, H_SUM] / n if n > 0.0 else np.nan
            held_p[j, H_SUM] = 0.0
            held_p[j, H_COUNT] = 0.0
        held_v[v, HV_CLOSED] += 1.0
        held_v[v, HV_START] += CM_BUCKET_S
    imu_only = pred - held_v[v, HV_CHAIN]
    for p in range(n_v):
        j = cols[p]
        if not valid[j]:
            continue
        h = z_k[j] - imu_only
        held_p[j, H_SUM] += h
        held_p[j, H_COUNT] += 1.0
        interval = last_fresh[j, 1]
        gain = min(interval / HELD_TAU_S, 1.0) if interval > 0.0 else 1.0
        now = held_p[j, H_NOW]
        held_p[j, H_NOW] = h if now != now else now + gain * (h - now)


@njit(cache=True, error_model="numpy")
def _held_dispute(v, tk, cols, n_v, mon):
    """Every probe of variable v is in a dispute (two or more where ``HV_SOME``): at its start (time
    ``tk``, s), each probe's reference becomes the oldest of its ``HELD_BUCKETS`` closed buckets
    (its mean 5.5-6.5 s before; NaN without that history, as within ``HELD_BUCKETS`` s of a
    restart: no verdict then)."""
    held_p, held_v = mon[36], mon[37]
    if held_v[v, HV_DISPUTE] == 1.0:
        return
    held_v[v, HV_DISPUTE] = 1.0
    held_v[v, HV_SINCE] = tk
    enough = held_v[v, HV_NOTED] == 1.0 and held_v[v, HV_CLOSED] >= HELD_BUCKETS
    oldest = int(held_v[v, HV_CLOSED]) % HELD_BUCKETS  # the next to be overwritten
    for p in range(n_v):
        j = cols[p]
        held_p[j, H_REF] = held_p[j, oldest] if enough else np.nan


@njit(cache=True, error_model="numpy")
def _held_noise_share(interval):
    """The variance of a held reading's movement (its smoothed value less a bucket's mean) over the
    probe's noise variance, for readings every ``interval`` s."""
    if not interval > 0.0:
        return 2.0
    gain = min(interval / HELD_TAU_S, 1.0)
    return gain / (2.0 - gain) + min(interval / CM_BUCKET_S, 1.0)


@njit(cache=True, error_model="numpy")
def _movement_noise(j, noise_var, mon):
    """HELD_MOVE_SIGMAS standard deviations of probe j's noise in a movement of its held reading
    (SI; ``noise_var``, shape (n_probes,), each probe's noise variance)."""
    return HELD_MOVE_SIGMAS * math.sqrt(max(noise_var[j], 0.0) * _held_noise_share(mon[8][j, 1]))


@njit(cache=True, error_model="numpy")
def _coasts(v, tk, n_v, n_healthy, witnessed, mon):
    """Variable v, every probe of it in a dispute that began at most :data:`COAST_S` ago, coasts
    on the model: three probes or more (a pair against a third, and then the pair's survivor
    against it: the lift judges between two as well), two of them healthy at least (a dispute),
    measured otherwise (``witnessed``), in moving air, no model mismatch.

    The clock is the dispute's (``HV_SINCE``): it starts when every healthy probe first disputes
    and runs on while one probe is left alone (it counts as disputed) and through a readmission
    that disputes again, so that a second dispute without a step of agreement between does not
    coast.
    """
    held_v = mon[37]
    return (
        n_v >= 3
        and n_healthy >= 2
        and (witnessed >> v) & 1 == 1
        and mon[21][v] > CALM_Q_GAIN
        and not mon[16][v]
        and held_v[v, HV_DISPUTE] == 1.0
        and tk - held_v[v, HV_SINCE] <= COAST_S
    )


@njit(cache=True, error_model="numpy")
def _pair_disagrees(i, j, pair_n, pair_dis, window):
    """Probes i and j disagree: a full window of their pair (``window[j]`` samples) beyond
    ``DISAGREE``."""
    lo, hi = (i, j) if i < j else (j, i)
    return pair_n[lo, hi] >= window[j] and pair_dis[lo, hi] > DISAGREE


@njit(cache=True, error_model="numpy")
def _odd_one_out(j, cols, n_v, isolated, valid, pair_n, pair_dis, window, against_each=False):
    """Probe j disagrees with one or more (``against_each``: each) of two or more other healthy
    probes read this step, and none of those disagrees with another (``_pair_disagrees``: a pair
    not yet compared over a full window does not)."""
    others, against = 0, 0
    for q in range(n_v):
        i = cols[q]
        if i == j or isolated[i] or not valid[i]:
            continue
        disagrees = _pair_disagrees(i, j, pair_n, pair_dis, window)
        if against_each and not disagrees:
            return False
        against += disagrees
        for r in range(q):
            h = cols[r]
            if h != j and not isolated[h] and valid[h] and _pair_disagrees(i, h, pair_n, pair_dis, window):
                return False
        others += 1
    return others >= 2 and against >= 1


@njit(cache=True, error_model="numpy")
def _alone(j, cols, n_v, isolated, valid, pair_n, pair_dis, window):
    """Probe j disagrees with each of two or more other healthy probes read this step, which do
    not disagree with each other (:func:`_odd_one_out` against each)."""
    return _odd_one_out(j, cols, n_v, isolated, valid, pair_n, pair_dis, window, True)


@njit(cache=True, error_model="numpy")
def _parted_slowly(v, j, cols, n_v, isolated, valid, noise_var, mon, any_pace=False):
    """Probe j's held reading less the mean of the other healthy probes' (free of the model's error,
    which every probe shares) moved by more than HELD_MOVE_SIGMAS of its noise in a movement since
    the oldest of the ``HELD_BUCKETS`` buckets kept, less than LONE_JUMP_SHARE of that since the
    second newest (1.5-2.5 s ago; at any pace with ``any_pace``). False without that history."""
    held_p, held_v = mon[36], mon[37]
    closed = int(held_v[v, HV_CLOSED])
    if closed < HELD_BUCKETS:
        return False
    oldest, second = closed % HELD_BUCKETS, (closed - 2) % HELD_BUCKETS
    others_oldest, others_second, others_now, n = 0.0, 0.0, 0.0, 0
    for q in range(n_v):
        i = cols[q]
        if i == j or isolated[i] or not valid[i]:
            continue
        others_oldest += held_p[i, oldest]
        others_second += held_p[i, second]
        others_now += held_p[i, H_NOW]
        n += 1
    if n == 0:
        return False
    apart_now = held_p[j, H_NOW] - others_now / n
    parted = apart_now - (held_p[j, oldest] - others_oldest / n)
    lately = apart_now - (held_p[j, second] - others_second / n)
    if not (math.isfinite(parted) and math.isfinite(lately)):
        return False
    # The lone probe's own noise, as the held verdict's movement: the others' mean adds no more
    # than half of it again (two of them as noisy).
    slowly = any_pace or abs(lately) < LONE_JUMP_SHARE * abs(parted)
    return abs(parted) > _movement_noise(j, noise_var, mon) and slowly


@njit(cache=True, error_model="numpy")
def _referenced(cols, n_v, isolated, valid, mon):
    """Every healthy probe read this step has the reference of the dispute under way (none within
    HELD_BUCKETS s of a restart: no verdict can come)."""
    for p in range(n_v):
        j = cols[p]
        if not isolated[j] and valid[j] and not math.isfinite(mon[36][j, H_REF]):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _dispute_waits(
    v, tk, cols, n_v, isolated, valid, all_read, undecided, pair_n, pair_dis, window, noise_var, mon
):
    """Whether variable v's dispute waits at time ``tk`` (s): no probe of it is then isolated on its
    MSE (see LONE_WAIT_MAX_S). Starts the wait's clock (``HV_WAIT_START``) at its first step, kept
    until the dispute ends: one wait a dispute. A step that reads only some probes goes on with a
    wait under way (pitots at different rates).

    Parameters
    ----------
    cols : ndarray of int, shape (>= n_v,)
        The variable's probe columns.
    isolated, valid : ndarray of bool, shape (n_probes,)
        Isolated; read this step.
    all_read : bool
        Every healthy probe of the variable read this step.
    undecided : bool
        The held prediction judges (:func:`_held_judges`) but has named nobody yet, and the model
        asks to wait for it (``HV_SOME``).
    pair_n, pair_dis : ndarray, shape (n_probes, n_probes)
        Each pair's samples and windowed disagreement (upper triangle).
    window : ndarray of int, shape (n_probes,)
    noise_var : ndarray, shape (n_probes,)
        Each probe's noise variance (SI^2).
    mon : tuple
        The monitor's arrays (:class:`MonitorState`).
    """
    held_v = mon[37]
    start = held_v[v, HV_WAIT_START]
    if not all_read and start == start:
        return tk - start <= LONE_WAIT_MAX_S
    turned = held_v[v, HV_TURNED] == 1.0
    if not turned and not undecided:
        return False  # the held verdict judges, or nothing does (moving air)
    lone = False
    for p in range(n_v):
        j = cols[p]
        if lone or isolated[j] or not valid[j]:
            continue
        if turned:
            if _alone(j, cols, n_v, isolated, valid, pair_n, pair_dis, window):
                lone = _parted_slowly(v, j, cols, n_v, isolated, valid, noise_var, mon)
                break  # at most one probe is alone against others that agree
        elif _odd_one_out(j, cols, n_v, isolated, valid, pair_n, pair_dis, window):
            # Two quiet probes apart with a third between them are each odd one out; a verdict
            # can come only where every probe read has its reference.
            lone = _parted_slowly(v, j, cols, n_v, isolated, valid, noise_var, mon, True) and _referenced(
                cols, n_v, isolated, valid, mon
            )
    if not lone:
        return False
    if start != start:
        held_v[v, HV_WAIT_START] = tk
    return tk - held_v[v, HV_WAIT_START] <= LONE_WAIT_MAX_S


@njit(cache=True, error_model="numpy")
def _held_judges(v, q_gain, limit, mon):
    """Variable v's held prediction can judge a dispute: the model notes its corrections, says the
    prediction is to be trusted (``HV_TURNED``), and the air is calm (the process-noise gain
    ``q_gain[v]`` at most CALM_Q_GAIN, the corrections' buckets not bumpy for the common-mode
    ``limit``, SI)."""
    held_v = mon[37]
    if held_v[v, HV_NOTED] != 1.0 or held_v[v, HV_TURNED] == 1.0 or not q_gain[v] <= CALM_Q_GAIN:
        return False
    # The corrections' buckets spread: the air moves (q_gain is frozen in a dispute).
    return not _bumpy(_turbulence_limit(v, mon[32], True), limit)


@njit(cache=True, error_model="numpy")
def _held_verdict(v, cols, n_v, valid, isolated, pair_n, pair_dis, window, noise_var, q_gain, limit, mon):
    """Which of variable v's healthy probes held their course with the IMU's prediction while the
    others went off it (see ``HELD_BUCKETS``).

    Parameters
    ----------
    cols : ndarray of int, shape (>= n_v,)
        The variable's probe columns; the verdict's bits are positions in it.
    valid, isolated : ndarray of bool, shape (n_probes,)
        Read this step; isolated.
    pair_n, pair_dis : ndarray, shape (n_probes, n_probes)
        Each pair's samples and windowed disagreement (upper triangle).
    window : ndarray of int, shape (n_probes,)
    noise_var : ndarray, shape (n_probes,)
        Each probe's noise variance (SI^2).
    q_gain : ndarray, shape (3,)
        The process-noise gains (1: as configured).
    limit : float
        The variable's common-mode limit (SI): how bumpy the air is for its buckets.

    Returns
    -------
    int
        Bits by position: the probes that held; 0 for no verdict (air not calm, a probe without a
        reference, nobody moved, nobody stayed, one in between, or those that stayed disagree
        with each other).
    """
    held_p = mon[36]
    if not _held_judges(v, q_gain, limit, mon):
        return 0
    most = 0.0
    for p in range(n_v):
        j = cols[p]
        if isolated[j] or not valid[j]:
            continue
        moved = held_p[j, H_NOW] - held_p[j, H_REF]
        if not math.isfinite(moved):
            return 0
        most = max(most, abs(moved))
    stayed, n_moved = 0, 0
    for p in range(n_v):
        j = cols[p]
        if isolated[j] or not valid[j]:
            continue
        moved = abs(held_p[j, H_NOW] - held_p[j, H_REF])
        if moved <= HELD_STAY_SHARE * most:
            for q in range(p):
                if stayed & (1 << q) and _pair_disagrees(cols[q], j, pair_n, pair_dis, window):
                    return 0
            stayed |= 1 << p
        elif moved > _movement_noise(j, noise_var, mon):
            n_moved += 1
        else:
            return 0
    return stayed if n_moved > 0 else 0


@njit(cache=True, error_model="numpy")
def _confirmed(v, tk, verdict, mon):
    """Variable v's held verdict (bits, 0: none) once the same one has held for the model's
    ``HV_CONFIRM_S`` (0 unless the model sets it; time ``tk``, s) without a pause in judging
    longer than ``VERDICT_PAUSE_S``, else 0."""
    held_v = mon[37]
    paused = not 0.0 <= tk - held_v[v, HV_VERDICT_SEEN] <= VERDICT_PAUSE_S  # never judged: NaN
    held_v[v, HV_VERDICT_SEEN] = tk
    if verdict == 0 or verdict != held_v[v, HV_VERDICT] or paused:
        held_v[v, HV_VERDICT] = verdict
        held_v[v, HV_VERDICT_SINCE] = tk
    return verdict if verdict != 0 and tk - held_v[v, HV_VERDICT_SINCE] >= held_v[v, HV_CONFIRM_S] else 0


@njit(cache=True, error_model="numpy")
def isolate_silent(mon, evb, t, v, j, threshold):
    """A silent probe (dropout) is out; re-admission needs a full window of new readings."""
    mon[5][j] = True
    reset_window(mon, j)
    event(evb, t, EV_ISOLATED, v, j, np.nan, threshold, D_SILENT)


@njit(cache=True, error_model="numpy")
def _in_fusion(j, valid, isolated, arbitrate, flag):
    """Probe j is in this step's fusion: read, healthy, not kept out of a dispute."""
    return valid[j] and not isolated[j] and not (arbitrate and flag[j])


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _own_noise(j, noise_var, r_cfg):
    """Probe j's noise variance for the value given (:data:`OUTPUT_NOISE_FLOOR_RATIO`)."""
    return max(noise_var[j], OUTPUT_NOISE_FLOOR_RATIO * r_cfg[j])


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _given_fusion(v, cols, n_v, z_k, pred, valid, arbitrate, r_cfg, mse, mon, res):
    """The value given to the crew: the fused probes (read, healthy, not kept out of a dispute) weighed
    by their own noise, into ``res[5, v]`` (the measurement less the prediction ``pred``), in moving
    air (a process-noise gain above :data:`CALM_Q_GAIN`) or where the part of their windowed MSEs
    (``mse``, row of the step) common to every probe exceeds the noise of each. Left as the model's
    (eq. 30's MSE weights) otherwise, while a fused probe's noise or MSE is unknown, or while a
    reading is beyond :data:`GIVEN_GATE_SIGMAS` of its noise from the noise-weighted value, itself
    included (a fault at its first samples, before the MSE and the pairs see it). The probes' noise,
    pair counts, intervals, health and dispute flags and the gain come from ``mon``.

    Each noise (never below :data:`OUTPUT_NOISE_FLOOR_RATIO` of the configured) is shrunk towards
    their mean by as much of their spread as the estimates' own sampling error explains (positive
    part James-Stein). A probe's estimate from the pairs' variances, each over ``N`` samples (the
    pairs' count, at most 2 NOISE_TAU_S over the interval ``last_fresh[:, 1]``), has a standard error
    of about sqrt(3) r sqrt(2 / N): 14 % at 2.5 Hz, where three equally noisy probes would
    otherwise be weighed by chance. Two probes have one noise estimate between them: their plain
    mean.
    """
    isolated, last_fresh, noise_var, pair_n, flag = mon[5], mon[8], mon[9], mon[12], mon[25]
    moving = mon[21][v] > CALM_Q_GAIN
    m, r_sum, common, loudest, n_eff = 0, 0.0, np.inf, 0.0, np.inf
    for p in range(n_v):
        j = cols[p]
        if not _in_fusion(j, valid, isolated, arbitrate, flag):
            continue
        if not (math.isfinite(noise_var[j]) and math.isfinite(mse[j])):
            return
        r_own = _own_noise(j, noise_var, r_cfg)
        common = min(common, mse[j] - r_own)
        loudest = max(loudest, r_own)
        r_sum += r_own
        m += 1
        interval = last_fresh[j, 1]
        if interval > 0.0:
            n_eff = min(n_eff, 2.0 * NOISE_TAU_S / interval)
        for q in range(p + 1, n_v):
            i = cols[q]
            if _in_fusion(i, valid, isolated, arbitrate, flag):
                n_eff = min(n_eff, pair_n[min(i, j), max(i, j)])
    if m == 0 or not (moving or common > loudest):
        return
    r_mean = r_sum / m
    spread2 = 0.0
    for p in range(n_v):
        j = cols[p]
        if _in_fusion(j, valid, isolated, arbitrate, flag):
            spread2 += (_own_noise(j, noise_var, r_cfg) - r_mean) ** 2 / m
    sampling2 = 3.0 * r_mean * r_mean * 2.0 / max(n_eff, 1.0)
    keep = max(0.0, 1.0 - sampling2 / spread2) if spread2 > 0.0 else 0.0
    gw, gwe = 0.0, 0.0
    for p in range(n_v):
        j = cols[p]
        if _in_fusion(j, valid, isolated, arbitrate, flag):
            r_own = r_mean + keep * (_own_noise(j, noise_var, r_cfg) - r_mean)
            gw += 1.0 / r_own
            gwe += (z_k[j] - pred) / r_own
    given = gwe / gw
    for p in range(n_v):
        j = cols[p]
        if _in_fusion(j, valid, isolated, arbitrate, flag):
            if (z_k[j] - pred - given) ** 2 > GIVEN_GATE_SIGMAS * GIVEN_GATE_SIGMAS * _own_noise(
                j, noise_var, r_cfg
            ):
                return
    res[5, v] = given


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _take_noise(k, j, est, r_cfg, r_eff, o_noise):
    """Probe j's noise variance ``est`` (NaN: not known) into its effective variance (never below
    the configured one) and its output row ``k`` (a standard deviation)."""
    r_eff[j] = max(r_cfg[j], est) if math.isfinite(est) else r_cfg[j]
    o_noise[k, j] = math.sqrt(est) if math.isfinite(est) else np.nan


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _threshold(j, pvar, thr_abs, thr_mult, r_eff):
    """Probe j's MSE threshold (eq. 29): absolute if configured, else a multiple of the innovation's
    expected variance, the prediction's ``pvar`` plus the probe's noise."""
    return thr_abs[j] if thr_abs[j] > 0.0 else thr_mult[j] * (pvar + r_eff[j])


@njit(cache=True, error_model="numpy")
def _window_mse(ring_sum, ring_cnt, j):
    """Probe j's windowed MSE (NaN while its window is empty)."""
    return ring_sum[j] / ring_cnt[j] if ring_cnt[j] > 0 else np.nan


@njit(cache=True, error_model="numpy")
def _any_read(cols, m, valid):
    """Some probe of ``cols[:m]`` read this step."""
    for p in range(m):
        if valid[cols[p]]:
            return True
    return False


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def _unread_variable(k, tk, v, cols, m, pvar, prm, mon, outs, evb, judge):
    """:func:`monitor_variables` for a variable none of whose probes read at step ``k`` (the IMU
    steps faster than the air data): what the full pass would do, without its work. The pair
    statistics, noise estimates and MSE windows only change with readings (computed again they give
    the values the last step left), so only the threshold, which follows the prediction's variance
    ``pvar``, is new; and while ``judge``, a silent probe is isolated."""
    r_cfg, thr_mult, thr_abs, silent_s = prm[0], prm[2], prm[3], prm[6]
    isolated, last_fresh, noise_var, r_eff = mon[5], mon[8], mon[9], mon[22]
    ring_cnt, ring_sum = mon[2], mon[3]
    o_mse, o_thr, o_noise = outs[2], outs[3], outs[5]
    for p in range(m):
        j = cols[p]
        _take_noise(k, j, noise_var[j], r_cfg, r_eff, o_noise)
        o_thr[k, j] = _threshold(j, pvar, thr_abs, thr_mult, r_eff)
        o_mse[k, j] = _window_mse(ring_sum, ring_cnt, j)
    if judge:
        for p in range(m):
            j = cols[p]
            if not isolated[j] and is_silent(last_fresh, j, tk, silent_s):
                isolate_silent(mon, evb, tk, v, j, o_thr[k, j])


@njit(cache=True, error_model="numpy", fastmath=ARITHMETIC)
def monitor_variables(
    k,
    tk,
    z_k,
    valid,
    pred_v,
    pvar_v,
    var_of_probe,
    n_per_var,
    prm,
    mon,
    outs,
    evb,
    adaptive,
    decide,
    witnessed,
    scratch,
    res,
):
    """Monitor every variable's probes at step ``k`` and form their consolidated measurements.

    One call per step for all variables: the state tuples are handed over once (each hand-over
    costs the compiled code a reference count per array).

    Parameters
    ----------
    z_k : ndarray, shape (n_probes,)
        This step's readings (read only where ``valid``).
    pred_v, pvar_v : ndarray, shape (3,)
        Per variable (0 tas, 1 alpha, 2 beta): the model's predicted output and its variance
        ``H P H'`` (plus any error of the model's own inputs, e.g. the wind model's ground velocity).
        Variables without probes are skipped.
    prm : tuple
        ``(r_cfg, window, thr_mult, thr_abs, hysteresis, hold_s, silent_s, stuck_s, cm_limit)``,
        per probe but ``silent_s`` and ``stuck_s``; ``cm_limit`` 0 where the model cannot tell a
        common-mode error (the cross-check).
    mon, outs, evb : tuple
        :class:`MonitorState` arrays, the output arrays (see :func:`adsmon.core.engine.output_views`;
        row ``k`` is written), event buffers.
    adaptive : bool
        False: the plain EKF (every valid probe fused with equal weight, nothing judged).
    decide : bool
        False while the filter settles after monitoring starts (biases and noise still being
        learnt): everything is computed, nothing is judged.
    witnessed : int
        Bits of the variables the model also measures this step without their probes (the
        five-state model's alpha, through a ready lift fit): those may coast on it (:data:`COAST_S`).
    res : ndarray, shape (6, 3)
        Written per variable: the consolidated measurement minus the prediction and its noise
        variance, for the model's update (NaN: no update this step); 1.0 where a model mismatch
        asks the model to restart the variable's state from the consolidated value (else 0.0); the
        consolidated value, the mean of the healthy probes read this step (NaN if none); the
        spread of the fused probes about their weighted mean beyond what their noise explains
        (variance, >= 0; 0 with one probe): how much they disagree now; and the given value's
        measurement less the prediction (the same probes, in moving air weighed by their own
        noise, :data:`OUTPUT_NOISE_FLOOR_RATIO`; 0 while the variable coasts, :data:`COAST_S`; NaN
        with no update), which is ``o_fused``.
    """
    r_cfg, window, thr_mult, thr_abs, hysteresis, hold_s, silent_s, stuck_s = prm[:8]
    run_value, run_since, stuck = mon[26], mon[27], mon[28]
    isolated, below_since = mon[5], mon[6]
    last_fresh, noise_var, e2_single, e2_n = mon[8], mon[9], mon[10], mon[11]
    mism, spread_v, ratio_v, q_gain = mon[16], mon[19], mon[20], mon[21]
    r_eff = mon[22]
    ring, ring_pos, ring_cnt, ring_sum, ring_pushes = mon[0], mon[1], mon[2], mon[3], mon[4]
    pair_n, pair_m, pair_v, pair_dis = mon[12], mon[13], mon[14], mon[24]
    flag, all_cols, n_cols = mon[25], mon[29], mon[30]
    o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median = outs
    calibrating = not decide
    for v in range(3):
        res[0, v] = np.nan
        res[1, v] = np.nan
        res[2, v] = 0.0
        res[3, v] = np.nan
        res[4, v] = 0.0
        res[5, v] = np.nan
        if n_per_var[v] == 0:
            continue
        cols, n_v = columns(v, var_of_probe, all_cols, n_cols)
        pred = pred_v[v]
        pvar = pvar_v[v]
        if not _any_read(cols, n_v, valid):
            _unread_variable(k, tk, v, cols, n_v, pvar, prm, mon, outs, evb, adaptive and decide)
            continue

        # Noise: pairs first (they need this step's readings), then each probe's estimate.
        spread = _update_pairs(
            cols,
            n_v,
            z_k,
            valid,
            window,
            isolated,
            pair_n,
            pair_m,
            pair_v,
            pair_dis,
            mon[34],
            last_fresh,
            r_eff,
            calibrating,
        )
        if math.isfinite(spread):
            spread_v[v] = spread
        for p in range(n_v):
            j = cols[p]
            est = noise_var[j]
            if n_v >= 2:
                s = _noise_estimate(cols, n_v, j, pair_n, pair_v, scratch)
                if math.isfinite(s):
                    est = max(s, 0.0)
            elif valid[j] and not isolated[j] and not mism[v]:
                e = z_k[j] - pred
                c = e2_n[j] + 1
                mse_j = ring_sum[j] / ring_cnt[j] if ring_cnt[j] > 0 else 0.0
                if calibrating or c < window[j]:
                    a = 1.0 / min(c, NOISE_SAMPLES)
                elif mse_j < hysteresis[j] * thr_mult[j] * (pvar + r_eff[j]):
                    interval = last_fresh[j, 1]
                    a = max(1.0 / c, interval / NOISE_TAU_S) if interval == interval else 1.0 / c
                else:
                    a = 0.0  # off the model: not noise to learn
                if a > 0.0:
                    e2_n[j] = c
                    e2_single[j] += (
                        a * (e * e - pvar - e2_single[j]) if c > 1 else e * e - pvar - e2_single[j]
                    )
                if e2_n[j] >= window[j]:
                    est = max(e2_single[j], 0.0)
            noise_var[j] = est
            _take_noise(k, j, est, r_cfg, r_eff, o_noise)

        # Windowed MSE and thresholds (eqs. 27-29).
        n_healthy, n_full, n_exceed = 0, 0, 0
        for p in range(n_v):
            j = cols[p]
            thr = _threshold(j, pvar, thr_abs, thr_mult, r_eff)
            o_thr[k, j] = thr
            if valid[j]:
                e = z_k[j] - pred
                o_innov[k, j] = e
                push(ring, ring_pos, ring_cnt, ring_sum, ring_pushes, window, j, e * e)
                if not abs(z_k[j] - run_value[j]) <= STUCK_TOLERANCE * abs(z_k[j]) + 1e-12:
                    run_value[j] = z_k[j]
                    run_since[j] = tk
                    stuck[j] = False
            mse = _window_mse(ring_sum, ring_cnt, j)
            o_mse[k, j] = mse
            if not isolated[j]:
                n_healthy += 1
                if valid[j] and ring_cnt[j] >= window[j]:
                    n_full += 1
                    if mse > thr:
                        n_exceed += 1

        if adaptive:
            _held_track(v, tk, cols, n_v, z_k, valid, pred, mon)
        reinit = False
        stayed = 0  # the probes the IMU says held their course in a dispute (bits by position)
        some = mon[37][v, HV_SOME] == 1.0  # it judges a dispute of some probes too
        if adaptive and decide:
            if stuck_s > 0.0 and n_v >= 2:
                # A reading frozen for stuck_s while another healthy probe's reading moves: a stuck sensor
                # (a vane that no longer follows the flow), seen even in steady flight.
                moving = False
                for p in range(n_v):
                    i = cols[p]
                    if not isolated[i] and valid[i] and tk - run_since[i] < stuck_s:
                        moving = True
                if moving:
                    n_stuck = 0
                    for p in range(n_v):
                        j = cols[p]
                        if valid[j] and not isolated[j] and tk - run_since[j] >= stuck_s:
                            isolated[j] = True
                            stuck[j] = True
                            below_since[j] = np.nan
                            event(evb, tk, EV_ISOLATED, v, j, o_mse[k, j], o_thr[k, j], D_STUCK)
                            n_healthy -= 1
                            n_stuck += 1
                    if n_stuck > 0:
                        # The stuck probes steered the model until now: the others' windows measured
                        # them against it, so they start new ones (none full, none exceeding).
                        for p in range(n_v):
                            if not isolated[cols[p]]:
                                reset_window(mon, cols[p])
                        n_full, n_exceed = 0, 0
            # An exceeding probe is isolated only if it also disagrees with another healthy probe (or it
            # has none left to compare with). Every healthy probe off the model while they agree with
            # each other is a model mismatch.
            # The last healthy probe of several (the others isolated) is in the same place: off the
            # model alone is no proof against it (turbulence after two vanes froze), what persists is.
            all_agree = n_healthy >= 1 and n_v >= 2
            n_disputed = 0
            for p in range(n_v):
                j = cols[p]
                flag[j] = False
                if isolated[j]:
                    continue
                partners = 0
                for q in range(n_v):
                    i = cols[q]
                    if i != j and not isolated[i] and valid[i]:
                        partners += 1
                disputed = _disputed(j, cols, n_v, isolated, valid, pair_n, pair_dis, window)
                flag[j] = partners == 0 or disputed
                n_disputed += disputed and valid[j]
                if disputed or (partners == 0 and n_healthy >= 2):
                    all_agree = False
            # Every healthy probe read in a dispute (one against the others, two drifting together
            # against the third): a majority is no proof, and the model has followed it. The IMU's
            # own prediction says who held its course (on the five-state model's airspeed, of a
            # dispute of some probes too: HV_SOME).
            all_disputed, any_read, all_read = n_v >= 2 and prm[8][cols[0]] > 0.0, False, True
            for p in range(n_v):
                j = cols[p]
                if not isolated[j]:
                    if not valid[j]:
                        all_read = False
                    else:
                        any_read = True
                        if not flag[j]:
                            all_disputed = False
            # The five-state model's airspeed is judged in a dispute of some probes as well (two quiet
            # probes apart, a noisier third between them that follows the model: a quiet one of a
            # drifting pair, or the healthy third).
            some_disputed = all_disputed or (some and n_disputed >= 2 and prm[8][cols[0]] > 0.0)
            if some_disputed and any_read:
                _held_dispute(v, tk, cols, n_v, mon)
                stayed = _confirmed(
                    v,
                    tk,
                    _held_verdict(
                        v,
                        cols,
                        n_v,
                        valid,
                        isolated,
                        pair_n,
                        pair_dis,
                        window,
                        noise_var,
                        q_gain,
                        prm[8][cols[0]],
                        mon,
                    ),
                    mon,
                )
            elif all_read:
                _end_dispute(mon[37], v)  # over (a step that read only some probes says nothing)
            if n_v >= 2 and n_exceed > 0 and n_exceed == n_healthy and n_full == n_healthy and all_agree:
                # A repeated mismatch is not evidence of a fault by itself (a gust front, turbulence):
                # the common-mode test below judges what persists.
                if not mism[v]:
                    event(evb, tk, EV_MODEL_MISMATCH, v, -1, np.nan, np.nan, D_PROBES_AGREE)
                mism[v] = True
                q_gain[v] = min(q_gain[v] * MISMATCH_Q_BOOST, Q_GAIN_MAX)
                reinit = True
                for p in range(n_v):
                    reset_window(mon, cols[p])
            else:
                # Every healthy probe of several judged off the model at once, in dispute, two of
                # them agreeing: a majority running away has pulled the model towards it, so the
                # one nearest the model stays (the last one left is then judged by what persists).
                # When they all disagree with each other, all go.
                keep, best, n_off, pair_agrees = -1, np.inf, 0, False
                for p in range(n_v):
                    j = cols[p]
                    if not isolated[j] and valid[j] and flag[j] and ring_cnt[j] >= window[j]:
                        if o_mse[k, j] > o_thr[k, j]:
                            n_off += 1
                            if o_mse[k, j] / o_thr[k, j] < best:
                                best, keep = o_mse[k, j] / o_thr[k, j], j
                        for q in range(p + 1, n_v):
                            i = cols[q]
                            lo, hi = (i, j) if i < j else (j, i)
                            if not isolated[i] and valid[i] and pair_n[lo, hi] >= window[j]:
                                if pair_dis[lo, hi] <= DISAGREE:
                                    pair_agrees = True
                if not (n_v >= 2 and n_healthy >= 2 and n_off == n_healthy and pair_agrees) or stayed != 0:
                    keep = -1  # (where the IMU settled the dispute, its verdict alone spares probes)
                # A lone probe that parted slowly, in a turn, or on the five-state model's airspeed
                # in calm air a probe odd one out while the verdict names nobody: the dispute waits
                # (LONE_WAIT_MAX_S).
                waiting = (
                    some_disputed
                    and (stayed == 0 or not some)
                    and _dispute_waits(
                        v,
                        tk,
                        cols,
                        n_v,
                        isolated,
                        valid,
                        all_read,
                        some and _held_judges(v, q_gain, prm[8][cols[0]], mon),
                        pair_n,
                        pair_dis,
                        window,
                        noise_var,
                        mon,
                    )
                )
                for p in range(n_v):
                    j = cols[p]
                    if valid[j]:
                        if not isolated[j] and n_v >= 2 and not flag[j]:
                            continue  # off the model, but with the others: not this probe's fault
                        if isolated[j] and stuck[j]:
                            continue  # a stuck probe comes back once its reading moves again
                        if isolated[j] and held_out(mon, v):
                            continue  # held out on the witness's word (see _release)
                        if j == keep:
                            continue
                        if stayed & (1 << p):
                            continue  # held its course while the others went off it
                        if waiting and not isolated[j]:
                            continue  # the dispute is undecided for now
                        iso, bs, ev = next_health(
                            isolated[j],
                            below_since[j],
                            o_mse[k, j],
                            o_thr[k, j],
                            ring_cnt[j] >= window[j],
                            tk,
                            hysteresis[j],
                            hold_s[j],
                        )
                        isolated[j] = iso
                        below_since[j] = bs
                        if ev >= 0:
                            event(evb, tk, ev, v, j, o_mse[k, j], o_thr[k, j], D_NONE)
                    elif not isolated[j] and is_silent(last_fresh, j, tk, silent_s):
                        isolate_silent(mon, evb, tk, v, j, o_thr[k, j])
                if mism[v] and n_exceed == 0 and n_full == n_healthy and n_full > 0:
                    all_low = True
                    for p in range(n_v):
                        j = cols[p]
                        if not isolated[j] and o_mse[k, j] >= hysteresis[j] * o_thr[k, j]:
                            all_low = False
                    if all_low:
                        mism[v] = False
                        event(evb, tk, EV_MODEL_RESTORED, v, -1, np.nan, np.nan, D_NONE)

        # Fusion (eq. 30) over the healthy probes; the median of all readings when none is healthy.
        # Two probes that disagree with each other are kept out until one is judged, while another
        # healthy probe disputes neither: they must not steer the model that arbitrates between them
        # (the quietest probe drifting would otherwise pull the estimate along and get a healthy
        # partner isolated). When every probe is in a dispute (one probe against all the others, or
        # a frozen pair against the one healthy vane) all stay in: the model alone is not trusted to
        # coast (but for alpha's first COAST_S with the lift), and a majority is no proof. Not in
        # the cross-check, which has no model of its own (its common-mode limit is 0).
        # ``flag`` now marks the disputed probes (the decisions above are done with it).
        arbitrate = coast = False
        if adaptive and decide and prm[8][cols[0]] > 0.0:
            n_healthy = 0
            for p in range(n_v):
                j = cols[p]
                read_healthy = valid[j] and not isolated[j]
                if not isolated[j]:
                    n_healthy += 1
                flag[j] = read_healthy and _disputed(j, cols, n_v, isolated, valid, pair_n, pair_dis, window)
                if read_healthy and not flag[j]:
                    arbitrate = True
            if stayed != 0 and (not arbitrate or some):
                # A dispute, and the IMU says who held its course: they settle it, before a probe
                # in no dispute (read this step, and not isolated above: the decisions spare them).
                arbitrate = True
                for p in range(n_v):
                    flag[cols[p]] = (stayed & (1 << p)) == 0
            elif not arbitrate and _coasts(v, tk, n_v, n_healthy, witnessed, mon):
                arbitrate = coast = True  # every vane out: the IMU and the lift judge (COAST_S)
        sw, swe, swe2, swr, sw2r, s_ok, n_ok, n_read = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0
        for p in range(n_v):
            j = cols[p]
            if not valid[j]:
                continue
            scratch[n_read] = z_k[j]
            n_read += 1
            if adaptive and isolated[j]:
                continue
            if arbitrate and flag[j]:
                continue  # the model, not the disputed pair, settles who is right
            if adaptive:
                basis = o_mse[k, j] if ring_cnt[j] > 0 else pvar + r_eff[j]
                w = 1.0 / max(basis, MSE_FLOOR_RATIO * r_eff[j])
            else:
                w = 1.0
            o_weight[k, j] = w
            sw += w
            swe += w * (z_k[j] - pred)
            swe2 += w * (z_k[j] - pred) ** 2
            swr += w * r_eff[j]
            sw2r += w * w * r_eff[j]
            s_ok += z_k[j]
            n_ok += 1
        innovation, variance, consolidated = np.nan, np.nan, np.nan
        if sw > 0.0:
            for p in range(n_v):
                j = cols[p]
                if valid[j] and not (adaptive and isolated[j]):
                    o_weight[k, j] /= sw
            innovation = swe / sw
            variance = sw2r / (sw * sw)
            consolidated = s_ok / n_ok
            if adaptive:
                # sum_j w_j ((e_j - innovation)^2 - r_j (1 - w_j)), normalised weights w_j, from
                # the sums above.
                excess = swe2 / sw - innovation * innovation - swr / sw + variance
                res[4, v] = max(excess, 0.0)
            res[5, v] = innovation
            if adaptive and math.isfinite(spread_v[v]) and spread_v[v] < CALM_DISAGREE:
                _given_fusion(v, cols, n_v, z_k, pred, valid, arbitrate, r_cfg, o_mse[k], mon, res)
            o_fused[k, v] = pred + res[5, v]
            if v == 0:
                mon[32][0, 5] = consolidated  # the airspeed that scales the angles' common-mode test
            if adaptive and not reinit:
                # Innovation covariance matching, only while the probes agree (a fault is differential).
                expected = pvar + variance
                r = innovation * innovation / expected if expected > 0.0 else 1.0
                ratio_v[v] += RATIO_GAIN * (r - ratio_v[v])
                if n_v < 2 or (math.isfinite(spread_v[v]) and spread_v[v] < DISAGREE):
                    g = q_gain[v] * max(ratio_v[v], 1e-3) ** Q_ADAPT_EXPONENT
                    q_gain[v] = min(max(g, 1.0), Q_GAIN_MAX)
        elif n_read > 0 and coast:
            # Every vane out while alpha coasts: the model, which the lift relation updates, is the
            # value given (its innovation 0: the lift's update at the vanes' rate goes on).
            o_fused[k, v] = pred
            res[5, v] = 0.0
        elif n_read > 0 and tk - mon[35][v, W_LAST] <= CM_SYNTHETIC_FRESH_S:
            # No probe healthy, but the witness read lately: the model, which takes the witness's
            # value (the lift's airspeed) while no probe is healthy, is the value given (a
            # synthetic airspeed).
            o_fused[k, v] = pred
        elif n_read > 0:
            o_fused[k, v] = median(scratch, n_read)
            o_median[k, v] = True
        res[0, v] = innovation
        res[1, v] = variance
        res[2, v] = 1.0 if reinit else 0.0
        res[3, v] = consolidated
    if adaptive:
        update_lost(var_of_probe, n_per_var, isolated, mon[15], tk, evb)


@njit(cache=True, error_model="numpy")
def common_mode(
    k,
    tk,
    correction_v,
    witness_v,
    var_of_probe,
    n_per_var,
    prm,
    mon,
    z_k,
    valid,
    outs,
    evb,
    scratch,
    imu_driven=True,
    turned=False,
    long_straight=False,
):
    """The common-mode test of every variable after the model's update at step ``k``, time ``tk``.

    ``correction_v`` (3,) is what the step's measurement updates (or a re-initialisation) changed in
    the model's value of each variable beyond its prediction from the IMU: a gust comes and goes, a
    common error (every pitot iced, a runaway of all) keeps adding up. ``witness_v`` (2, 3): an
    independent measure of the model's error in each variable (SI, NaN: none; the five-state
    model's lift relation gives one for the airspeed), and the model's value it was taken at.
    Beyond the variable's limit (``prm[8]``; for the angles as the wind across the airflow, m/s)
    every healthy probe is isolated (``detail: common_mode``), the output row becomes their median
    and the process-noise gain returns to 1 (the model coasts on the IMU); probes isolated on the
    witness's word are held out until their readings come back to it (:func:`_release`).
    Returns a bit per variable isolated (``1 << v``).

    ``imu_driven``: the model's prediction integrates the IMU (the five-state model), whose biases and
    scale errors leave a steady rate in the corrections that the usual rate must learn, even while a
    window is beyond its limit; False for the wind model (a prediction from the ground velocity),
    which learns its usual rate in calm air only and whose window sums spread less (see
    :func:`_common_mode`). ``turned``: the wind model's airflow turned within the window
    (:func:`adsmon.core.wind._windows_turned`), whose sums then spread more; ``long_straight``: it
    kept its direction over the last ``CM_WIND_LONG_BUCKETS`` s, whose sum is then judged too.
    """
    isolated, below_since, q_gain, lost, mism = mon[5], mon[6], mon[21], mon[15], mon[16]
    held_off, held = mon[17], mon[18]
    buckets, cm, base, wit = mon[31], mon[32], mon[33], mon[35]
    all_cols, n_cols, cm_limit = mon[29], mon[30], prm[8]
    o_fused, o_mse, o_thr, o_median = outs[0], outs[2], outs[3], outs[6]
    found = 0
    for v in range(3):
        if n_per_var[v] == 0:
            continue
        cols, n_v = columns(v, var_of_probe, all_cols, n_cols)
        limit = cm_limit[cols[0]]
        if witness_v[0, v] == witness_v[0, v]:
            wit[v, W_LAST] = tk
        if held[v] == held[v]:
            _release(v, tk, cols, n_v, z_k, valid, witness_v, limit, held_off, held, scratch)
        healthy = 0
        for p in range(n_v):
            if not isolated[cols[p]]:
                healthy += 1
        if limit <= 0.0 or healthy == 0:
            continue
        correction = correction_v[v]
        if v > 0:
            if lost[0]:
                continue  # airspeed lost: the angles' kinematics and their scale are not known
            # Angles as the wind across the airflow that would explain them (m/s): one limit,
            # whatever the aircraft flies at.
            correction *= cm[0, 5]
        witness, value = witness_v[0, v], witness_v[1, v]
        if v > 0:
            witness *= cm[0, 5]
            value *= cm[0, 5]
        if not math.isfinite(correction):
            continue
        code = _common_mode(
            v,
            tk,
            correction,
            buckets,
            cm,
            base,
            limit,
            imu_driven,
            witness,
            value,
            wit,
            turned,
            long_straight,
        )
        if not code:
            continue
        if code == CM_WITNESSED:
            held[v] = tk
            held_off[v] = np.nan
        found |= 1 << v
        for p in range(n_v):
            j = cols[p]
            if not isolated[j]:
                isolated[j] = True
                below_since[j] = np.nan
                event(evb, tk, EV_ISOLATED, v, j, o_mse[k, j], o_thr[k, j], D_COMMON_MODE)
        cm[v, 0] = np.nan  # the window starts again
        wit[v, W_SUSPECT] = 0.0
        mism[v] = False  # no longer a model mismatch: a fault
        q_gain[v] = 1.0
        read = _readings_median(cols, n_v, z_k, valid, scratch)
        if read == read:
            o_fused[k, v] = read
            o_median[k, v] = True
    return found


@njit(cache=True, error_model="numpy")
def _readings_median(cols, n_v, z_k, valid, scratch):
    """The median of the readings of a variable's probes (``cols[:n_v]``) at this step (NaN:
    none read)."""
    n_read = 0
    for p in range(n_v):
        if valid[cols[p]]:
            scratch[n_read] = z_k[cols[p]]
            n_read += 1
    return median(scratch, n_read) if n_read > 0 else np.nan


@njit(cache=True, error_model="numpy")
def _release(v, tk, cols, n_v, z_k, valid, witness_v, limit, held_off, held, scratch):
    """Variable v's probes isolated on the witness's word (``held``: the time the witness was
    last read, NaN when not held) are let back to the usual re-admission once the median of
    their readings is within ``CM_HOLD_SHARE`` of the limit of the witness's value (the model's
    less the witness; the distance smoothed by ``CM_HOLD_GAIN``), or the witness has not been
    read for ``CM_HOLD_STALE_S``: until then the model they would be judged against is the one
    that followed them."""
    if not (witness_v[0, v] == witness_v[0, v] and witness_v[1, v] == witness_v[1, v]):
        if tk - held[v] > CM_HOLD_STALE_S:
            held[v] = np.nan
        return
    held[v] = tk
    read = _readings_median(cols, n_v, z_k, valid, scratch)
    if read != read:
        return
    off = read - (witness_v[1, v] - witness_v[0, v])
    held_off[v] = off if held_off[v] != held_off[v] else held_off[v] + CM_HOLD_GAIN * (off - held_off[v])
    if abs(held_off[v]) < CM_HOLD_SHARE * limit:
        held[v] = np.nan


@njit(cache=True, error_model="numpy")
def witness_last(mon, v):
    """Variable v's witness over the last closed bucket of its window (NaN: none read): at an
    isolation on its word, the model's error then."""
    n_closed = int(mon[32][v, 1])
    if n_closed < 1:
        return np.nan
    return mon[35][v, (n_closed - 1) % CM_BUCKETS]


@njit(cache=True, error_model="numpy")
def held_out(mon, v):
    """Whether variable v's probes are held out on the witness's word (:func:`_release`)."""
    return mon[18][v] == mon[18][v]


@njit(cache=True, error_model="numpy")
def update_phase(t, ok, reason, scal_phase, hold_s, evb):
    """Monitored-phase switch with a hold: ``scal_phase = [monitoring, t_condition_changed,
    t_monitoring_started]``.

    ``ok`` says whether this step's conditions allow monitoring; ``reason`` the detail code when not.
    Returns +1 when monitoring starts this step, -1 when it stops, 0 otherwise.
    """
    monitoring = scal_phase[0] == 1.0
    if ok == monitoring:
        scal_phase[1] = np.nan
        return 0
    if scal_phase[1] != scal_phase[1]:
        scal_phase[1] = t
    if t - scal_phase[1] < hold_s:
        return 0
    scal_phase[1] = np.nan
    if ok:
        scal_phase[0] = 1.0
        scal_phase[2] = t
        event(evb, t, EV_MONITORING_STARTED, -1, 0, np.nan, np.nan, D_AIRBORNE)
        return 1
    scal_phase[0] = 0.0
    event(evb, t, EV_MONITORING_STOPPED, -1, 0, np.nan, np.nan, reason)
    return -1


@njit(cache=True, error_model="numpy")
def settled(t, scal_phase, settle_s):
    """True once monitoring has run ``settle_s`` since it started: decisions may be taken."""
    return scal_phase[0] == 1.0 and t - scal_phase[2] >= settle_s


@njit(cache=True, error_model="numpy")
def imu_noise(u, u_prev, est, count):
    """Per-axis IMU white-noise variance from successive differences, ``var(u_k - u_k-1) / 2``.

    An upper bound (real motion between samples counts too, vibration is noise to the model);
    ``est`` (6,) and ``count`` (1,) are updated in place.
    """
    c = count[0] + 1
    count[0] = c
    a = 1.0 / min(c, 2000)
    for i in range(6):
        d = u[i] - u_prev[i]
        est[i] += a * (0.5 * d * d - est[i])


def _held_state(n: int) -> np.ndarray:
    """The held readings per probe (n, ``H_N``): no bucket closed, the open one empty."""
    held = np.empty((n, H_N))
    for j in range(n):
        _clear_held_probe(held, j)
    return held


def _witness_state() -> np.ndarray:
    """The common-mode test's witness state (3, ``W_N``): nothing read, nothing suspected."""
    wit = np.full((3, W_N), np.nan)
    wit[:, W_SUSPECT] = 0.0
    return wit


class MonitorState:
    """What the monitor keeps between calls, for any model's kernel.

    ``arrays`` is the tuple the compiled code takes, in this order: the MSE rings (0 values (n, w),
    1 position, 2 count, 3 running sum, 4 pushes since the exact re-sum), 5 ``isolated``, 6
    ``below_since``, 7 ``last_z``, 8 ``last_fresh`` (n, 2: last reading's time, mean interval), 9
    noise variance estimate, 10/11 single-probe innovation average and count, 12-14 pair count, mean
    and variance (n, n), then per variable (3,): 15 ``lost``, 16 in mismatch, 17 the smoothed
    distance of the readings from the witness's value and 18 the time the witness was last read
    while the probes are held out on its word (NaN: not held; see :func:`_release`), 19 spread, 20
    innovation ratio, 21 process-noise gain; 22 the effective R per probe; 23 the latest attitude
    (2,); 24 each pair's windowed disagreement (n, n); 25 scratch flags (n,); 26/27 each probe's
    unchanged reading and since when, 28 isolated as stuck (n,); 29/30 each variable's probe columns
    (3, n) and their number (3,; -1 until found); 31 the common-mode test's buckets of corrections
    (3, ``CM_BUCKETS``) and 32 its scalars (3, 9: current bucket's start, buckets closed, the
    corrections' usual rate per bucket, buckets that left the window, the current bucket's sum, in
    row 0 the latest consolidated airspeed, the variance of the window's buckets, buckets the rate
    has learnt from, the variance of the buckets that left the window); 33 the buckets that left the
    window, then those the rate learnt from (3, 2 ``CM_BASE_BUCKETS``); 34 each pair's windowed
    squared deviation and mean deviation (2, n, n), whose larger reading is ``pair_dis``; 35 the
    common-mode test's witness and value per bucket, and when it was last read (3, ``W_N``, see
    :func:`_common_mode`); 36 each probe's held readings (n, ``H_N``) and 37 their sums per
    variable (3, 13; see :func:`_held_track`; ``held_confirm_s`` its ``HV_CONFIRM_S``,
    ``held_some`` its ``HV_SOME`` for the variables of ``HELD_VARIABLES``).
    """

    def __init__(
        self, n_probes: int, window_max: int, held_confirm_s: float = 0.0, held_some: bool = False
    ) -> None:
        n = n_probes
        self.counts = np.zeros(N_COUNTS, dtype=np.int64)
        self.arrays = (
            np.zeros((n, window_max)),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.bool_),
            np.full(n, np.nan),
            np.full(n, np.nan),
            np.full((n, 2), np.nan),
            np.full(n, np.nan),
            np.zeros(n),
            np.zeros(n, dtype=np.int64),
            np.zeros((n, n), dtype=np.int64),
            np.zeros((n, n)),
            np.zeros((n, n)),
            np.zeros(3, dtype=np.bool_),
            np.zeros(3, dtype=np.bool_),
            np.full(3, np.nan),
            np.full(3, np.nan),
            np.full(3, np.nan),
            np.ones(3),
            np.ones(3),
            np.zeros(n),
            np.full(2, np.nan),
            np.zeros((n, n)),
            np.zeros(n, dtype=np.bool_),
            np.full(n, np.nan),
            np.full(n, np.nan),
            np.zeros(n, dtype=np.bool_),
            np.zeros((3, max(n, 1)), dtype=np.int64),
            np.full(3, -1, dtype=np.int64),
            np.zeros((3, CM_BUCKETS)),
            np.array([[np.nan, 0.0, 0.0, 0.0, 0.0, np.nan, 0.0, 0.0, 0.0]] * 3),
            np.zeros((3, 2 * CM_BASE_BUCKETS)),
            np.zeros((2, n, n)),
            _witness_state(),
            _held_state(n),
            np.array(
                [
                    [0.0, np.nan, 0.0, 0.0, 0.0, np.nan, 0.0, 0.0, np.nan, held_confirm_s, np.nan, np.nan]
                    + [float(held_some and (HELD_VARIABLES >> v) & 1)]
                    for v in range(3)
                ]
            ),
        )
        self.buffers = event_buffers()

    @property
    def isolated(self) -> np.ndarray:
        return self.arrays[5]

    @property
    def noise_sigma(self) -> np.ndarray:
        """Each probe's estimated noise standard deviation (NaN while not known)."""
        return np.sqrt(self.arrays[9])

    def count_dict(self) -> dict[str, int]:
        """Samples used and rejected so far, by :data:`adsmon.core.engine.COUNT_NAMES`."""
        from .engine import COUNT_NAMES

        return {name: int(c) for name, c in zip(COUNT_NAMES, self.counts)}

    @property
    def q_gain(self) -> np.ndarray:
        """Process-noise gain per variable (1: as configured)."""
        return self.arrays[21]


#: Capacity of the event buffers (a kernel stops early and is called again when they fill).
EVENT_BUFFER = 4096


def event_buffers(capacity: int = EVENT_BUFFER) -> tuple:
    """The kernels' event buffers: t, kind, variable, probe column, MSE, threshold, detail, count."""
    return (
        np.empty(capacity),
        np.empty(capacity, dtype=np.int64),
        np.empty(capacity, dtype=np.int64),
        np.empty(capacity, dtype=np.int64),
        np.empty(capacity),
        np.empty(capacity),
        np.empty(capacity, dtype=np.int64),
        np.zeros(1, dtype=np.int64),
    )
