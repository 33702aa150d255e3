"""Adapters: what a message means. MAVLink and dataflash messages become channel samples in SI.

Transport (files, sockets, pymavlink/pyulog objects) stays in the source modules; adapters only read
message fields by name, convert units and choose the clock:

- MAVLink: the vehicle's boot time (``time_boot_ms``, or ``time_usec`` when it is a boot time, i.e.
  under ~31 years); messages without one (VFR_HUD, AIRSPEED, AIRSPEED_AUTOCAL) take the latest
  boot time seen on the link (the newest; before the first one they are counted and dropped).
  RAW_IMU and SCALED_IMU* are in mG and mrad/s (ArduPilot), HIGHRES_IMU in m/s^2 and rad/s.
  Only the vehicle is read: the first system that sends an IMU or ATTITUDE message.
- Dataflash: ``TimeUS`` (or ``TimeMS``); fields selected by name from the log's own FMT, so the
  schema drift between ArduPilot versions (IMU/IMU2 vs IMU with ``I``; ARSP Health vs H) is handled.

Beside the samples, adapters read what the flight phase and the sensors are:

- Parameters (PARAM_VALUE, PARM, ULog's) become ``parameter`` channels; the autopilot's minimum
  airspeed (ArduPlane ``AIRSPEED_MIN``, before 4.5 ``ARSPD_FBW_MIN``; PX4 ``FW_AIRSPD_MIN``; all
  m/s, the indicated/calibrated airspeed the autopilot flies by) a ``min_airspeed`` channel.
- The source's own landed state becomes a ``landed`` channel (1 on the ground): MAVLink
  EXTENDED_SYS_STATE (MAV_LANDED_STATE_ON_GROUND; IN_AIR, TAKEOFF, LANDING and UNDEFINED are
  not on the ground), ULog vehicle_land_detected.landed, dataflash STAT.isFlying (ArduPlane).
- What is not a sensor is marked with the reason (:meth:`ChannelCollector.not_a_probe`):
  ArduPilot's AOA/SSA (dataflash AOA, MAVLink AOA_SSA from an ArduPilot autopilot) are the AHRS's
  estimates, not vanes; VFR_HUD's airspeed is the autopilot's estimate when no airspeed sensor
  is configured (``ARSPD_TYPE`` 0, ``ARSPD_ENABLE`` 0), on a multicopter (HEARTBEAT MAV_TYPE), or
  when it equals VFR_HUD's groundspeed (ArduCopter sends the GPS ground speed); dataflash ARSP of
  an instance whose type is 0; ULog airspeed_validated with no airspeed sensor (no ``airspeed``
  topic, ``SYS_HAS_NUM_ASPD`` 0, the airspeed circuit breaker set, or a multicopter).

  ``ARSPD_USE = 0`` does *not* make an airspeed an estimate: it only tells ArduPlane not to fly
  on the sensor, which is still read, logged in ARSP and sent in VFR_HUD while healthy
  (``vfr_hud_airspeed()`` tests the type, not the use). The SITL log of the shared set has
  ``ARSPD_TYPE = 2, ARSPD_USE = 0`` and its ARSP matches the simulator's true airspeed within 3 %:
  a real probe, monitored.
- A MAVLink boot time that jumps back by more than ``REBOOT_JUMP_S`` to less than half of the
  newest one is a vehicle reboot: the collector starts a new boot session. A smaller jump back
  (a replayed burst) keeps the clock, and its samples are late. Dataflash and ULog files hold
  one boot each (the autopilot starts a new file when it boots).
"""

from __future__ import annotations

import math
import operator
import struct

import numpy as np
from numba import njit

from ..core.gravity import STANDARD_GRAVITY
from ..core.recording import WIDTH, ChannelCollector

MG_TO_M_S2 = STANDARD_GRAVITY / 1000.0
DEG = math.pi / 180.0
#: time_usec above this (about 31.7 years in microseconds) is a UNIX time, not a boot time.
EPOCH_USEC = 1e15
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8  # a component that is not a flight controller (gimbal, GCS, ...)
MAV_LANDED_STATE_ON_GROUND = 1
#: MAV_TYPE of rotorcraft without wings (VTOL types 19-25 are not among them: they may fly a pitot).
MULTICOPTER_TYPES = frozenset((2, 3, 4, 13, 14, 15, 29, 35))
TRIPLEX_NAMES = {"TAS": "tas", "AOA": "alpha", "SSA": "beta"}
#: A boot time this far behind the newest one (and below half of it) is a vehicle reboot, s.
REBOOT_JUMP_S = 10.0
#: The autopilot's minimum airspeed (m/s), by parameter name; rank 0 wins over rank 1.
MIN_AIRSPEED_PARAMETERS = {"AIRSPEED_MIN": 0, "FW_AIRSPD_MIN": 0, "ARSPD_FBW_MIN": 1}
#: ArduPilot's airspeed sensor type parameter per sensor instance (0: none).
ARSPD_TYPE_PARAMETERS = ("ARSPD_TYPE", "ARSPD2_TYPE")
#: PX4's airspeed circuit breaker: this value disables the airspeed sensor checks (no sensor).
PX4_CBRK_AIRSPD_CHK = 162128
#: VFR_HUD airspeed equal to its groundspeed on this share of the samples in motion (over
#: ``SAME_AS_GROUND_MIN`` of them, ground speed above ``MOVING_M_S``) is not a pitot.
SAME_AS_GROUND_SHARE = 0.95
SAME_AS_GROUND_MIN = 20
MOVING_M_S = 1.0
AOA_ESTIMATE = "ArduPilot's AHRS estimate of angle of attack and sideslip, not a vane"

MAVLINK_TYPES = (
    "HEARTBEAT",
    "HIGHRES_IMU",
    "RAW_IMU",
    "SCALED_IMU",
    "SCALED_IMU2",
    "SCALED_IMU3",
    "ATTITUDE",
    "VFR_HUD",
    "AIRSPEED",
    "AOA_SSA",
    "NAMED_VALUE_FLOAT",
    "SCALED_PRESSURE",
    "GLOBAL_POSITION_INT",
    "GPS_RAW_INT",
    "AIRSPEED_AUTOCAL",
    "PARAM_VALUE",
    "EXTENDED_SYS_STATE",
)
VEHICLE_TYPES = frozenset(("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "ATTITUDE"))


def _imu_instance(m) -> int:
    """The IMU's ``id`` field (a MAVLink 2 extension); not the class's ``id``, the message id."""
    return int(vars(m).get("id", 0))


class MavlinkAdapter:
    """Feeds MAVLink messages of one vehicle into a :class:`ChannelCollector`.

    Parameters
    ----------
    collector : ChannelCollector
    counts : dict
        Updated in place: ``messages``, ``other_system``, ``untimed_dropped``, ``bad_data``, ...
    """

    def __init__(self, collector: ChannelCollector, counts: dict[str, int]) -> None:
        self.out = collector
        self.counts = counts
        self.system: int | None = None
        self.ardupilot = False
        self.autopilot: int | None = None
        self.vehicle_type: int | None = None
        self.boot_s = math.nan
        self.parameters: dict[str, float] = {}
        self._vfr_moving = 0
        self._vfr_same_as_ground = 0
        self._vfr_reason: str | None = None
        self._handlers = {
            "HIGHRES_IMU": self._highres_imu,
            "RAW_IMU": self._raw_imu,
            "SCALED_IMU": self._scaled_imu,
            "SCALED_IMU2": self._scaled_imu,
            "SCALED_IMU3": self._scaled_imu,
            "ATTITUDE": self._attitude,
            "VFR_HUD": self._vfr_hud,
            "AIRSPEED": self._airspeed,
            "AOA_SSA": self._aoa_ssa,
            "NAMED_VALUE_FLOAT": self._named_value_float,
            "SCALED_PRESSURE": self._scaled_pressure,
            "GLOBAL_POSITION_INT": self._global_position_int,
            "GPS_RAW_INT": self._gps_raw_int,
            "AIRSPEED_AUTOCAL": self._airspeed_autocal,
            "HEARTBEAT": self._heartbeat,
            "PARAM_VALUE": self._param_value,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
        }

    def feed(self, msg) -> None:
        """Read one pymavlink message."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.counts["bad_data"] = self.counts.get("bad_data", 0) + 1
            return
        handler = self._handlers.get(mtype)
        if handler is None:
            return
        src = msg.get_srcSystem()
        if self.system is None and mtype in VEHICLE_TYPES:
            self.system = src
        if self.system is not None and src != self.system and mtype != "HEARTBEAT":
            self.counts["other_system"] = self.counts.get("other_system", 0) + 1
            return
        self.counts["messages"] = self.counts.get("messages", 0) + 1
        handler(msg)

    def feed_table(self, table) -> None:
        """Read a whole log's frames at once: what :meth:`feed` of each, in file order, gives.

        The types of :data:`COLUMNAR_TYPES` are converted a column at a time; the others
        (HEARTBEAT, PARAM_VALUE, VFR_HUD: what changes the judgement of the air data) go through
        their handlers one by one, in file order. What depends on order is worked out over the
        whole file first: the vehicle (the first system to send an IMU or ATTITUDE), and the boot
        clock (:func:`boot_clock`, :meth:`_seen` over every boot time in file order), which gives
        each frame the clock and the boot session it would meet in :meth:`feed`. The channels
        reach the collector in the order of their first samples.

        Parameters
        ----------
        table
            A :class:`~adsmon.sources.fast_mavlink.FrameTable` (or the same calls): ``len``,
            ``src`` (int, shape (n,), file order), ``types()``, ``rows(type)``, ``columns(type)``
            (a structured array, or None), ``text(bytes)`` and ``messages(type)``.
        """
        n = len(table)
        src = np.asarray(table.src)
        present = [t for t in table.types() if t in self._handlers and len(table.rows(t))]
        columns_of = {t: table.columns(t) for t in present if t in COLUMNAR_TYPES}
        if any(t in CLOCK_TYPES and columns_of.get(t) is None for t in present):
            # A type whose boot times set the clock cannot be read as columns: frame by frame.
            self._feed_each(table)
            return
        # The vehicle: before its first IMU or ATTITUDE frame every system is read.
        first = -1
        if self.system is None:
            firsts = [int(table.rows(t)[0]) for t in present if t in VEHICLE_TYPES]
            first = min(firsts, default=n)
            system = int(src[first]) if first < n else None
        else:
            system = self.system
        accepted = np.ones(n, np.bool_)
        if system is not None:
            accepted[first + 1 :] = src[first + 1 :] == system
            accepted[table.rows("HEARTBEAT")] = True
        kept = int(accepted.sum())
        if kept:
            self.counts["messages"] = self.counts.get("messages", 0) + kept
        if kept < n:
            self.counts["other_system"] = self.counts.get("other_system", 0) + n - kept

        # Each type's frames of the vehicle: columns (boot times, samples), or message objects.
        clock_t = np.full(n, np.nan)
        columnar, by_row = [], []
        for mtype in present:
            rows = table.rows(mtype)
            mine = accepted[rows]
            columns = columns_of.get(mtype)
            if columns is None:
                messages = table.messages(mtype)
                by_row.extend((int(r), m) for r, m, ok in zip(rows, messages, mine, strict=True) if ok)
                continue
            rows, columns = rows[mine], columns[mine]
            t, keep, samples = COLUMNAR_TYPES[mtype](columns, table.text)
            if t is not None:
                clock_t[rows] = t
            columnar.append((rows, keep, samples))

        before, session, boot_s, reboots = boot_clock(clock_t, self.boot_s, self.out.session, REBOOT_JUMP_S)
        # A sample's time: its own boot time, or the clock as it stood (untimed types, UNIX times).
        sample_t = np.where(np.isnan(clock_t), before, clock_t)

        chunks = []  # (first row, order within the row, kind, label, session, rows, t, values, priority)
        for rows, keep, samples in columnar:
            for order, (kind, label, values, priority, mask) in enumerate(samples):
                pick = np.ones(len(rows), np.bool_) if keep is None else keep.copy()
                if mask is not None:
                    pick &= mask
                r = rows[pick]
                if not len(r):
                    continue
                v = values[pick]
                s_r = session[r]
                for s in np.unique(s_r).tolist():
                    at = s_r == s
                    r_s = r[at]
                    chunks.append((int(r_s[0]), order, kind, label, s, r_s, sample_t[r_s], v[at], priority))

        # The row-by-row handlers, each at the clock, session and vehicle of its frame.
        recorder = _RowRecorder(self.out)
        collector, self.out = self.out, recorder
        try:
            by_row.sort(key=lambda item: item[0])
            for row, m in by_row:
                self.system = system if row > first else None
                self.boot_s = float(before[row])
                recorder.row, recorder.session = row, int(session[row])
                self._handlers[m.get_type()](m)
        finally:
            self.out = collector
        self.system = system
        self.boot_s = boot_s
        chunks.extend(recorder.chunks())
        chunks.sort(key=lambda c: (c[0], c[1]))
        for kind, label, s, t, values, priority in _merged(chunks):
            collector.extend(kind, label, t, values, priority, session=s)
        if reboots:
            self.counts["reboots"] = self.counts.get("reboots", 0) + reboots
            for _ in range(reboots):
                collector.new_session()

    def _feed_each(self, table) -> None:
        """:meth:`feed` of every frame of ``table``, in file order."""
        frames = []
        for mtype in table.types():
            frames.extend(zip(table.rows(mtype).tolist(), table.messages(mtype), strict=True))
        frames.sort(key=lambda item: item[0])
        for _, m in frames:
            self.feed(m)

    # -- clocks ---------------------------------------------------------------------------------
    def _boot_ms(self, ms: int) -> float:
        t = ms * 1e-3
        self._seen(t)
        return t

    def _boot_us(self, us: int) -> float:
        if us < EPOCH_USEC:
            t = us * 1e-6
            self._seen(t)
            return t
        return self._untimed()

    def _seen(self, t: float) -> None:
        self.boot_s, reboot = clock_step(self.boot_s, t, REBOOT_JUMP_S)
        if reboot:
            self.counts["reboots"] = self.counts.get("reboots", 0) + 1
            self.out.new_session()

    def _untimed(self) -> float:
        # Before any boot time was seen the sample has no place on the clock: NaN, which the
        # assembler counts as dropped_no_time (IMU and ATTITUDE always carry a boot time).
        return self.boot_s

    # -- messages ---------------------------------------------------------------------------------
    def _heartbeat(self, m) -> None:
        # Only the flight controller says what the vehicle is: a gimbal, camera or companion
        # computer on the same system sends MAV_AUTOPILOT_INVALID, a ground station another system.
        if m.autopilot == MAV_AUTOPILOT_INVALID:
            return
        if self.system is not None and m.get_srcSystem() != self.system:
            return
        was = (self.ardupilot, self.vehicle_type)
        self.ardupilot = m.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
        self.autopilot = m.autopilot
        self.vehicle_type = m.type
        if (self.ardupilot, self.vehicle_type) != was:
            self._judge_air_data()

    def _param_value(self, m) -> None:
        name = _text(m.param_id)
        value = float(m.param_value)
        if self.autopilot == MAV_AUTOPILOT_PX4 and m.param_type in (1, 2, 3, 4, 5, 6):
            # PX4 packs integer parameters bytewise into the float (PARAM_ENCODE_BYTEWISE).
            value = float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
        self.parameters[name] = value
        t = self._untimed()
        self.out.add("parameter", name, t, value)
        rank = MIN_AIRSPEED_PARAMETERS.get(name)
        if rank is not None and value > 0:
            self.out.add("min_airspeed", name, t, value, priority=rank)
        if name in ARSPD_TYPE_PARAMETERS or name == "ARSPD_ENABLE":
            self._judge_air_data()

    def _extended_sys_state(self, m) -> None:
        on_ground = 1.0 if m.landed_state == MAV_LANDED_STATE_ON_GROUND else 0.0
        self.out.add("landed", "EXTENDED_SYS_STATE", self._untimed(), on_ground)

    def _airspeed_sensor_configured(self) -> bool | None:
        """From ArduPilot's parameters: is an airspeed sensor configured (None: not logged)?"""
        p = self.parameters
        if p.get("ARSPD_ENABLE") == 0:
            return False
        types = [p[name] for name in ARSPD_TYPE_PARAMETERS if name in p]
        if not types:
            return None
        return any(t != 0 for t in types)

    def _judge_air_data(self) -> None:
        """Mark or clear VFR_HUD and AOA_SSA as estimates from what is known so far."""
        reason = None
        configured = self._airspeed_sensor_configured()
        if self.vehicle_type in MULTICOPTER_TYPES and not configured:
            reason = (
                f"a multicopter (HEARTBEAT MAV_TYPE {self.vehicle_type}) with no airspeed sensor: "
                "VFR_HUD airspeed is the autopilot's estimate, not a pitot"
            )
        elif self.ardupilot and configured is False:
            reason = (
                "ARSPD_TYPE = 0 (no airspeed sensor configured): VFR_HUD airspeed is ArduPilot's estimate"
            )
        elif (
            self._vfr_moving >= SAME_AS_GROUND_MIN
            and self._vfr_same_as_ground >= SAME_AS_GROUND_SHARE * self._vfr_moving
        ):
            reason = (
                f"VFR_HUD airspeed equals its groundspeed ({self._vfr_same_as_ground} of "
                f"{self._vfr_moving} samples in motion): an estimate, not a pitot"
            )
        if reason != self._vfr_reason:
            self._vfr_reason = reason
            self.out.not_a_probe("eas", "VFR_HUD", reason)
        aoa = AOA_ESTIMATE.replace("AHRS", "AHRS (AOA_SSA)") if self.ardupilot else None
        self.out.not_a_probe("alpha", "AOA_SSA", aoa)
        self.out.not_a_probe("beta", "AOA_SSA", aoa)

    def _highres_imu(self, m) -> None:
        label = f"HIGHRES_IMU[{_imu_instance(m)}]"
        self.out.add(
            "imu", label, self._boot_us(m.time_usec), (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro)
        )

    def _raw_imu(self, m) -> None:
        label = f"RAW_IMU[{_imu_instance(m)}]"
        self.out.add("imu", label, self._boot_us(m.time_usec), _milli_imu(m))

    def _scaled_imu(self, m) -> None:
        self.out.add("imu", m.get_type(), self._boot_ms(m.time_boot_ms), _milli_imu(m))

    def _attitude(self, m) -> None:
        self.out.add("attitude", "ATTITUDE", self._boot_ms(m.time_boot_ms), (m.roll, m.pitch, m.yaw))

    def _vfr_hud(self, m) -> None:
        self.out.add("eas", "VFR_HUD", self._untimed(), m.airspeed, priority=2)
        if m.groundspeed > MOVING_M_S:
            self._vfr_moving += 1
            self._vfr_same_as_ground += m.airspeed == m.groundspeed
            if self._vfr_moving >= SAME_AS_GROUND_MIN:
                self._judge_air_data()

    def _airspeed(self, m) -> None:
        self.out.add("eas", f"AIRSPEED[{m.id}]", self._untimed(), m.airspeed, priority=1)

    def _aoa_ssa(self, m) -> None:
        t = self._boot_us(m.time_usec)
        self.out.add("alpha", "AOA_SSA", t, m.AOA * DEG, priority=2)
        self.out.add("beta", "AOA_SSA", t, m.SSA * DEG, priority=2)

    def _named_value_float(self, m) -> None:
        name = _text(m.name)
        kind = _triplex_kind(name)
        if kind is None:
            return
        value = m.value if kind == "tas" else m.value * DEG
        self.out.add(kind, f"NAMED_VALUE_FLOAT {name}", self._boot_ms(m.time_boot_ms), value, priority=0)

    def _scaled_pressure(self, m) -> None:
        t = self._boot_ms(m.time_boot_ms)
        self.out.add("pressure", "SCALED_PRESSURE", t, (m.press_abs * 100.0, m.temperature / 100.0 + 273.15))

    def _global_position_int(self, m) -> None:
        t = self._boot_ms(m.time_boot_ms)
        self.out.add("position", "GLOBAL_POSITION_INT", t, (m.lat * 1e-7 * DEG, m.alt * 1e-3), priority=1)
        self.out.add("velocity", "GLOBAL_POSITION_INT", t, (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01))

    def _gps_raw_int(self, m) -> None:
        if m.fix_type < 3:
            return
        t = self._boot_us(m.time_usec)
        self.out.add("position", "GPS_RAW_INT", t, (m.lat * 1e-7 * DEG, m.alt * 1e-3), priority=2)

    def _airspeed_autocal(self, m) -> None:
        self.out.add("eas2tas", "AIRSPEED_AUTOCAL", self._untimed(), m.EAS2TAS)


@njit(cache=True)
def clock_step(boot_s, t, jump_s):
    """The newest boot time after one at ``t`` (s), and whether ``t`` is a reboot.

    Streams interleave slightly older stamps, so the clock keeps the newest; a jump back of more
    than ``jump_s`` and towards zero (under half the clock) is a reboot: a new boot session with
    its own clock. ``boot_s`` NaN: no boot time yet.
    """
    if boot_s != boot_s:
        return t, False
    if t < boot_s - jump_s and t < 0.5 * boot_s:
        return t, True
    if t > boot_s:
        return t, False
    return boot_s, False


@njit(cache=True)
def boot_clock(t, boot_s, session, jump_s):
    """:func:`clock_step` (what :meth:`MavlinkAdapter._seen` does) over a whole file: the clock
    each frame meets, and its session.

    Parameters
    ----------
    t : ndarray of float64, shape (n,)
        Each frame's boot time in file order, s; NaN for a frame without one (it leaves the
        clock as it is).
    boot_s : float
        The newest boot time before the first frame, s (NaN: none yet).
    session : int
        The boot session before the first frame.
    jump_s : float
        :data:`REBOOT_JUMP_S`.

    Returns
    -------
    before : ndarray of float64, shape (n,)
        The newest boot time before each frame, s (NaN before the first one).
    sessions : ndarray of int64, shape (n,)
        Each frame's boot session (a frame whose boot time is a reboot starts the next one).
    boot_s : float
        The newest boot time after the last frame, s.
    reboots : int
    """
    n = t.shape[0]
    before = np.empty(n)
    sessions = np.empty(n, np.int64)
    reboots = 0
    for i in range(n):
        before[i] = boot_s
        x = t[i]
        if x == x:
            boot_s, reboot = clock_step(boot_s, x, jump_s)
            if reboot:
                reboots += 1
                session += 1
        sessions[i] = session
    return before, sessions, boot_s, reboots


class _RowRecorder:
    """The collector's stand-in while :meth:`MavlinkAdapter.feed_table` runs handlers one by one:
    it keeps their samples per channel, with the row of each channel's first sample."""

    def __init__(self, collector: ChannelCollector) -> None:
        self._collector = collector
        self._channels: dict = {}
        self.row = 0
        self.session = 0

    def add(
        self, kind: str, label: str, t: float, values, priority: int = 1, estimated: bool = False
    ) -> None:
        key = (kind, label, self.session)
        entry = self._channels.get(key)
        if entry is None:
            entry = self._channels[key] = (self.row, len(self._channels), priority, [], [], [])
        entry[3].append(self.row)
        entry[4].append(t)
        entry[5].append(values)

    def not_a_probe(self, kind: str, label: str, reason: str | None) -> None:
        self._collector.not_a_probe(kind, label, reason)

    def chunks(self) -> list[tuple]:
        """``(first row, order, kind, label, session, rows, t, values, priority)`` per channel."""
        return [
            (row, order, kind, label, session, np.asarray(rows), ts, vs, priority)
            for (kind, label, session), (row, order, priority, rows, ts, vs) in self._channels.items()
        ]


def _merged(chunks: list[tuple]):
    """``(kind, label, session, t, values, priority)`` per channel, in the order of ``chunks``;
    a channel's samples from several chunks (two raw names read as one) merged in file order."""
    by_key: dict = {}
    for _, _, kind, label, session, rows, t, values, priority in chunks:
        by_key.setdefault((kind, label, session), []).append((rows, t, values, priority))
    for (kind, label, session), parts in by_key.items():
        if len(parts) == 1:
            _, t, values, priority = parts[0]
        else:
            width = WIDTH.get(kind, 1)
            order = np.argsort(np.concatenate([p[0] for p in parts]), kind="stable")
            t = np.concatenate([np.asarray(p[1], dtype=float) for p in parts])[order]
            values = np.concatenate([np.asarray(p[2], dtype=float).reshape(len(p[0]), width) for p in parts])[
                order
            ]
            priority = parts[0][3]
        yield kind, label, session, t, values, priority


# -- columns: the handlers of the frequent types, a whole type at a time ------------------------
# Each takes a type's columns (a structured array of the vehicle's frames, file order) and the
# char-field decoder, and returns the frames' boot times (s, NaN without one; None: none at all),
# which frames give samples (None: all), and the samples: (kind, label, values, priority, which
# frames, None: all). Values are those of the handlers, bit for bit: each column as float64 first,
# then the same operations in the same order.


def _f8(column) -> np.ndarray:
    return column.astype(np.float64)


def _time_boot_ms(c) -> np.ndarray:
    return _f8(c["time_boot_ms"]) * 1e-3


def _time_usec(c) -> np.ndarray:
    us = c["time_usec"]
    return np.where(us < EPOCH_USEC, _f8(us) * 1e-6, np.nan)


def _instances(c, mtype: str):
    """``(label, mask)`` per IMU instance (the ``id`` extension field, 0 without it)."""
    if "id" not in c.dtype.names:
        return [(f"{mtype}[0]", None)]
    ids = c["id"]
    return [(f"{mtype}[{i}]", ids == i) for i in np.unique(ids).tolist()]


def _columns_highres_imu(c, text):
    values = np.column_stack([_f8(c[f]) for f in ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro")])
    return _time_usec(c), None, [("imu", label, values, 1, m) for label, m in _instances(c, "HIGHRES_IMU")]


def _milli_imu_columns(c) -> np.ndarray:
    acc = [_f8(c[f]) * MG_TO_M_S2 for f in ("xacc", "yacc", "zacc")]
    gyro = [_f8(c[f]) * 1e-3 for f in ("xgyro", "ygyro", "zgyro")]
    return np.column_stack(acc + gyro)


def _columns_raw_imu(c, text):
    values = _milli_imu_columns(c)
    return _time_usec(c), None, [("imu", label, values, 1, m) for label, m in _instances(c, "RAW_IMU")]


def _columns_scaled_imu(mtype: str):
    def columns(c, text):
        return _time_boot_ms(c), None, [("imu", mtype, _milli_imu_columns(c), 1, None)]

    return columns


def _columns_attitude(c, text):
    return (
        _time_boot_ms(c),
        None,
        [
            (
                "attitude",
                "ATTITUDE",
                np.column_stack([_f8(c["roll"]), _f8(c["pitch"]), _f8(c["yaw"])]),
                1,
                None,
            )
        ],
    )


def _columns_airspeed(c, text):
    ids = c["id"]
    speed = _f8(c["airspeed"])
    return None, None, [("eas", f"AIRSPEED[{i}]", speed, 1, ids == i) for i in np.unique(ids).tolist()]


def _columns_aoa_ssa(c, text):
    return (
        _time_usec(c),
        None,
        [
            ("alpha", "AOA_SSA", _f8(c["AOA"]) * DEG, 2, None),
            ("beta", "AOA_SSA", _f8(c["SSA"]) * DEG, 2, None),
        ],
    )


def _columns_named_value_float(c, text):
    raws, code = np.unique(c["name"], return_inverse=True)
    value = _f8(c["value"])
    keep = np.zeros(len(c), np.bool_)
    # Names as the handler reads them (bytes that differ after a NUL are one name).
    codes_of: dict[str, list[int]] = {}
    for i, raw in enumerate(raws.tolist()):
        codes_of.setdefault(_text(text(raw)), []).append(i)
    samples = []
    for name, codes in codes_of.items():
        kind = _triplex_kind(name)
        if kind is None:
            continue
        mask = np.isin(code, codes)
        keep |= mask
        samples.append((kind, f"NAMED_VALUE_FLOAT {name}", value if kind == "tas" else value * DEG, 0, mask))
    # Only the triplex names are read, so only theirs set the clock.
    return np.where(keep, _time_boot_ms(c), np.nan), keep, samples


def _columns_scaled_pressure(c, text):
    values = np.column_stack([_f8(c["press_abs"]) * 100.0, _f8(c["temperature"]) / 100.0 + 273.15])
    return _time_boot_ms(c), None, [("pressure", "SCALED_PRESSURE", values, 1, None)]


def _columns_global_position_int(c, text):
    position = np.column_stack([_f8(c["lat"]) * 1e-7 * DEG, _f8(c["alt"]) * 1e-3])
    velocity = np.column_stack([_f8(c["vx"]) * 0.01, _f8(c["vy"]) * 0.01, _f8(c["vz"]) * 0.01])
    return (
        _time_boot_ms(c),
        None,
        [
            ("position", "GLOBAL_POSITION_INT", position, 1, None),
            ("velocity", "GLOBAL_POSITION_INT", velocity, 1, None),
        ],
    )


def _columns_gps_raw_int(c, text):
    fixed = c["fix_type"] >= 3
    position = np.column_stack([_f8(c["lat"]) * 1e-7 * DEG, _f8(c["alt"]) * 1e-3])
    # A frame without a 3D fix is read (counted) but neither sampled nor timed.
    return np.where(fixed, _time_usec(c), np.nan), fixed, [("position", "GPS_RAW_INT", position, 2, None)]


def _columns_airspeed_autocal(c, text):
    return None, None, [("eas2tas", "AIRSPEED_AUTOCAL", _f8(c["EAS2TAS"]), 1, None)]


def _columns_extended_sys_state(c, text):
    on_ground = np.where(c["landed_state"] == MAV_LANDED_STATE_ON_GROUND, 1.0, 0.0)
    return None, None, [("landed", "EXTENDED_SYS_STATE", on_ground, 1, None)]


#: The types :meth:`MavlinkAdapter.feed_table` reads a column at a time (their handlers use only
#: the frame's fields and the clock).
COLUMNAR_TYPES = {
    "HIGHRES_IMU": _columns_highres_imu,
    "RAW_IMU": _columns_raw_imu,
    "SCALED_IMU": _columns_scaled_imu("SCALED_IMU"),
    "SCALED_IMU2": _columns_scaled_imu("SCALED_IMU2"),
    "SCALED_IMU3": _columns_scaled_imu("SCALED_IMU3"),
    "ATTITUDE": _columns_attitude,
    "AIRSPEED": _columns_airspeed,
    "AOA_SSA": _columns_aoa_ssa,
    "NAMED_VALUE_FLOAT": _columns_named_value_float,
    "SCALED_PRESSURE": _columns_scaled_pressure,
    "GLOBAL_POSITION_INT": _columns_global_position_int,
    "GPS_RAW_INT": _columns_gps_raw_int,
    "AIRSPEED_AUTOCAL": _columns_airspeed_autocal,
    "EXTENDED_SYS_STATE": _columns_extended_sys_state,
}
#: The types whose boot times set the clock.
CLOCK_TYPES = frozenset(
    (
        "HIGHRES_IMU",
        "RAW_IMU",
        "SCALED_IMU",
        "SCALED_IMU2",
        "SCALED_IMU3",
        "ATTITUDE",
        "AOA_SSA",
        "NAMED_VALUE_FLOAT",
        "SCALED_PRESSURE",
        "GLOBAL_POSITION_INT",
        "GPS_RAW_INT",
    )
)


def _text(value) -> str:
    """A char field: pymavlink's str (NULs stripped), or bytes."""
    return value.rstrip("\x00") if isinstance(value, str) else value.decode(errors="replace")


def _triplex_kind(name: str) -> str | None:
    """The kind of a NAMED_VALUE_FLOAT of the triplex convention (TAS1, AOA2, SSA3), else None."""
    kind = TRIPLEX_NAMES.get(name[:3])
    return kind if kind is not None and name[3:].isdigit() else None


def _milli_imu(m) -> tuple[float, ...]:
    return (
        m.xacc * MG_TO_M_S2,
        m.yacc * MG_TO_M_S2,
        m.zacc * MG_TO_M_S2,
        m.xgyro * 1e-3,
        m.ygyro * 1e-3,
        m.zgyro * 1e-3,
    )


# ------------------------------------------------------------------------------------------------
# ArduPilot dataflash
# ------------------------------------------------------------------------------------------------

DATAFLASH_TYPES = (
    "IMU",
    "IMU2",
    "IMU3",
    "ATT",
    "ARSP",
    "ASP2",
    "AOA",
    "CTUN",
    "BARO",
    "POS",
    "GPS",
    "PARM",
    "STAT",
)
_SECOND_INSTANCE = {"IMU2": 1, "IMU3": 2, "ASP2": 1}


def _dataflash_reader(fmt, names: tuple[str, ...]):
    """A fast reader of named numeric fields of one dataflash FMT, with DFReader's own scaling.

    ``DFMessage.__getattr__`` costs several microseconds a field; this reads ``_elements`` with
    the same multipliers (the format character's and FMTU's), which the tests compare against it.
    """
    plan = []
    # First value: the time in seconds (TimeUS, or TimeMS in old logs).
    if "TimeUS" in fmt.colhash:
        plan.append((fmt.colhash["TimeUS"], 1e6, None))
    else:
        plan.append((fmt.colhash["TimeMS"], 1e3, None))
    for name in names:
        i = fmt.colhash[name]
        mult = fmt.msg_mults[i]
        if mult is None:
            plan.append((i, None, None))
        elif 0.0 < mult < 1.0:
            plan.append((i, 1.0 / mult, None))  # DFReader divides here, for accuracy
        else:
            plan.append((i, None, mult))

    time_index, time_divisor, _ = plan[0]
    if all(divisor is None and mult is None for _, divisor, mult in plan[1:]):
        # Plain float fields (IMU, ARSP, ...): one C-level itemgetter call.
        getter = operator.itemgetter(*(i for i, _, _ in plan[1:]))
        if len(plan) == 2:
            return lambda elements: [elements[time_index] / time_divisor, getter(elements)]
        return lambda elements: [elements[time_index] / time_divisor, *getter(elements)]

    def read(elements):
        out = []
        for i, divisor, mult in plan:
            v = elements[i]
            if divisor is not None:
                v = v / divisor
            elif mult is not None:
                v = v * mult
            out.append(v)
        return out

    return read


class DataflashAdapter:
    """Feeds pymavlink DFReader messages into a :class:`ChannelCollector`."""

    def __init__(self, collector: ChannelCollector, counts: dict[str, int]) -> None:
        self.out = collector
        self.counts = counts
        self._readers: dict = {}
        self._imu_plans: dict = {}
        self._aoa_marked = False
        self._handlers = {
            "IMU": self._imu,
            "IMU2": self._imu,
            "IMU3": self._imu,
            "ATT": self._att,
            "ARSP": self._arsp,
            "ASP2": self._arsp,
            "AOA": self._aoa,
            "CTUN": self._ctun,
            "BARO": self._baro,
            "POS": self._pos,
            "GPS": self._gps,
            "PARM": self._parm,
            "STAT": self._stat,
        }

    def feed(self, m) -> None:
        """Read one DFReader message."""
        handler = self._handlers.get(m.fmt.name)
        if handler is not None:
            handler(m)

    @staticmethod
    def _instance(m) -> int:
        colhash = m.fmt.colhash
        if "I" in colhash:
            return int(m._elements[colhash["I"]])
        return _SECOND_INSTANCE.get(m.fmt.name, 0)

    def _fields(self, m, names: tuple[str, ...]) -> list:
        """``[t_s, *values]`` of the named fields."""
        key = (id(m.fmt), names)
        reader = self._readers.get(key)
        if reader is None:
            reader = self._readers[key] = _dataflash_reader(m.fmt, names)
        return reader(m._elements)

    _IMU_FIELDS = ("AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ")

    def _imu(self, m) -> None:
        # The most frequent message: its reader, instance column and channel appenders are worked
        # out once per FMT (and instance), so a sample costs two list appends.
        fmt = m.fmt
        plan = self._imu_plans.get(id(fmt))
        if plan is None:
            plan = self._imu_plans[id(fmt)] = (
                _dataflash_reader(fmt, self._IMU_FIELDS),
                fmt.colhash.get("I"),
                _SECOND_INSTANCE.get(fmt.name, 0),
                {},
            )
        read, i_col, default, channels = plan
        elements = m._elements
        instance = int(elements[i_col]) if i_col is not None else default
        append = channels.get(instance)
        if append is None:
            append = channels[instance] = self.out.appenders("imu", f"IMU[{instance}]")
        t, *values = read(elements)
        append[0](t)
        append[1](tuple(values))

    def _att(self, m) -> None:
        if "Yaw" in m.fmt.colhash:
            t, roll, pitch, yaw = self._fields(m, ("Roll", "Pitch", "Yaw"))
        else:
            (t, roll, pitch), yaw = self._fields(m, ("Roll", "Pitch")), math.nan
        self.out.add("attitude", "ATT", t, (roll * DEG, pitch * DEG, yaw * DEG))

    def _arsp(self, m) -> None:
        colhash = m.fmt.colhash
        health = "H" if "H" in colhash else "Health" if "Health" in colhash else None
        if health is not None and not m._elements[colhash[health]]:
            self.counts["airspeed_reported_unhealthy"] = self.counts.get("airspeed_reported_unhealthy", 0) + 1
        t, airspeed = self._fields(m, ("Airspeed",))
        self.out.add("eas", f"ARSP[{self._instance(m)}]", t, airspeed, priority=1)

    def _aoa(self, m) -> None:
        t, aoa, ssa = self._fields(m, ("AOA", "SSA"))
        if not self._aoa_marked:
            self._aoa_marked = True
            reason = AOA_ESTIMATE.replace("AHRS", "AHRS (AOA message)")
            self.out.not_a_probe("alpha", "AOA", reason)
            self.out.not_a_probe("beta", "AOA", reason)
        self.out.add("alpha", "AOA", t, aoa * DEG, priority=2)
        self.out.add("beta", "AOA", t, ssa * DEG, priority=2)

    def _parm(self, m) -> None:
        t, value = self._fields(m, ("Value",))
        name = m.Name
        self.out.add("parameter", name, t, value)
        rank = MIN_AIRSPEED_PARAMETERS.get(name)
        if rank is not None and value > 0:
            self.out.add("min_airspeed", name, t, value, priority=rank)
        if name in ARSPD_TYPE_PARAMETERS:
            instance = ARSPD_TYPE_PARAMETERS.index(name)
            reason = f"{name} = 0: no airspeed sensor configured" if value == 0 else None
            self.out.not_a_probe("eas", f"ARSP[{instance}]", reason)

    def _stat(self, m) -> None:
        # ArduPlane's own flying estimate (is_flying()): not flying is on the ground.
        if "isFlying" in m.fmt.colhash:
            t, flying = self._fields(m, ("isFlying",))
            self.out.add("landed", "STAT", t, 0.0 if flying else 1.0)

    def _ctun(self, m) -> None:
        if "E2T" in m.fmt.colhash:
            t, e2t = self._fields(m, ("E2T",))
            if e2t:
                self.out.add("eas2tas", "CTUN", t, e2t)

    def _baro(self, m) -> None:
        if self._instance(m) == 0:
            t, press, temp = self._fields(m, ("Press", "Temp"))
            self.out.add("pressure", "BARO[0]", t, (press, temp + 273.15))

    def _pos(self, m) -> None:
        t, lat, alt = self._fields(m, ("Lat", "Alt"))
        self.out.add("position", "POS", t, (lat * DEG, alt), priority=1)

    def _gps(self, m) -> None:
        t, status, lat, alt, speed, course, v_down = self._fields(
            m, ("Status", "Lat", "Alt", "Spd", "GCrs", "VZ")
        )
        if status >= 3 and self._instance(m) == 0:
            self.out.add("position", "GPS", t, (lat * DEG, alt), priority=2)
            # Ground speed and course over ground (deg); VZ is NED, positive down.
            c = course * DEG
            self.out.add("velocity", "GPS", t, (speed * math.cos(c), speed * math.sin(c), v_down))


# ------------------------------------------------------------------------------------------------
# PX4 ULog (columnar: topic name, multi-instance id, field arrays)
# ------------------------------------------------------------------------------------------------

ULOG_TOPICS = (
    "sensor_combined",
    "vehicle_attitude",
    "airspeed",
    "airspeed_validated",
    "vehicle_air_data",
    "vehicle_global_position",
    "vehicle_gps_position",
    "vehicle_local_position",
    "vehicle_land_detected",
)


def ulog_airspeed_estimate(topic_names: set[str], parameters: dict[str, float]) -> str:
    """Why PX4's airspeed_validated is an estimate here (empty: a sensor may feed it)."""
    mav_type = parameters.get("MAV_TYPE")
    if mav_type is not None and int(mav_type) in MULTICOPTER_TYPES and "airspeed" not in topic_names:
        return (
            f"a multicopter (MAV_TYPE {int(mav_type)}) with no airspeed sensor: "
            "airspeed_validated is an estimate"
        )
    if parameters.get("SYS_HAS_NUM_ASPD") == 0:
        return "SYS_HAS_NUM_ASPD = 0 (no airspeed sensor): airspeed_validated is PX4's estimate"
    if parameters.get("CBRK_AIRSPD_CHK") == PX4_CBRK_AIRSPD_CHK:
        return "CBRK_AIRSPD_CHK set (no airspeed sensor): airspeed_validated is PX4's estimate"
    if "airspeed" not in topic_names:
        return "no airspeed sensor topic in the log: airspeed_validated is PX4's estimate"
    return ""


def ulog_channels(topics: list[tuple[str, int, dict]], parameters: dict[str, float] | None = None) -> list:
    """Channels from ULog topics (each ``(name, multi_id, {field: ndarray})``, ``timestamp`` in us).

    ``parameters`` are the log's initial parameters (name -> value): they become ``parameter``
    channels (no time), FW_AIRSPD_MIN the ``min_airspeed``, and tell whether airspeed_validated
    is a sensor (see :func:`ulog_airspeed_estimate`).
    """
    import numpy as np

    from ..core.recording import Channel

    out = []
    # A corrupt file can hand over a parameter as raw bytes: only numbers are parameters.
    parameters = {
        str(k): float(v)
        for k, v in (parameters or {}).items()
        if isinstance(v, int | float | np.number) and math.isfinite(v)
    }
    airspeed_estimate = ulog_airspeed_estimate({name for name, _, _ in topics}, parameters)

    def add(kind, label, t_us, values, priority=1, estimate=""):
        values = np.asarray(values, dtype=float)
        out.append(
            Channel(
                kind,
                label,
                np.asarray(t_us, dtype=float) * 1e-6,
                values.reshape(len(t_us), -1),
                priority,
                estimate,
            )
        )

    for name, value in parameters.items():
        out.append(Channel("parameter", name, np.full(1, np.nan), np.full((1, 1), value)))
        rank = MIN_AIRSPEED_PARAMETERS.get(name)
        if rank is not None and value > 0:
            out.append(Channel("min_airspeed", name, np.full(1, np.nan), np.full((1, 1), value), rank))

    for name, multi_id, d in topics:
        t = d.get("timestamp")
        if t is None or not len(t):
            continue
        if name == "sensor_combined":
            acc = [d[f"accelerometer_m_s2[{i}]"] for i in range(3)]
            gyro = [d[f"gyro_rad[{i}]"] for i in range(3)]
            add(
                "imu",
                "sensor_combined" + (f"[{multi_id}]" if multi_id else ""),
                t,
                np.stack(acc + gyro, axis=1),
            )
        elif name == "vehicle_attitude" and multi_id == 0:
            w, x, y, z = (d[f"q[{i}]"] for i in range(4))
            roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
            yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            add("attitude", "vehicle_attitude", t, np.stack([roll, pitch, yaw], axis=1))
        elif name == "airspeed":
            if "true_airspeed_m_s" in d:
                add("tas", f"airspeed[{multi_id}]", t, d["true_airspeed_m_s"], priority=1)
            elif "indicated_airspeed_m_s" in d:
                add("eas", f"airspeed[{multi_id}]", t, d["indicated_airspeed_m_s"], priority=1)
        elif name == "airspeed_validated" and "true_airspeed_m_s" in d:
            add(
                "tas", "airspeed_validated", t, d["true_airspeed_m_s"], priority=2, estimate=airspeed_estimate
            )
        elif name == "vehicle_land_detected" and multi_id == 0 and "landed" in d:
            add("landed", "vehicle_land_detected", t, np.asarray(d["landed"], dtype=float))
        elif name == "vehicle_air_data" and multi_id == 0:
            temp_c = d.get("baro_temp_celcius", d.get("ambient_temperature"))
            if "baro_pressure_pa" in d and temp_c is not None:
                add(
                    "pressure",
                    "vehicle_air_data",
                    t,
                    np.stack([d["baro_pressure_pa"], temp_c + 273.15], axis=1),
                )
        elif name == "vehicle_global_position" and multi_id == 0:
            add("position", "vehicle_global_position", t, np.stack([np.radians(d["lat"]), d["alt"]], axis=1))
        elif name == "vehicle_gps_position" and multi_id == 0:
            lat = d.get("latitude_deg", d.get("lat", np.zeros(len(t))) * 1e-7)
            alt = d.get("altitude_msl_m", d.get("alt", np.zeros(len(t))) * 1e-3)
            add("position", "vehicle_gps_position", t, np.stack([np.radians(lat), alt], axis=1), priority=2)
        elif name == "vehicle_local_position" and multi_id == 0 and "vx" in d:
            add("velocity", "vehicle_local_position", t, np.stack([d["vx"], d["vy"], d["vz"]], axis=1))
    return out
