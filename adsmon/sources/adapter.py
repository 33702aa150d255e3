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
"""

from __future__ import annotations

import math
import operator

from ..core.gravity import STANDARD_GRAVITY
from ..core.recording import ChannelCollector

MG_TO_M_S2 = STANDARD_GRAVITY / 1000.0
DEG = math.pi / 180.0
#: time_usec above this (about 31.7 years in microseconds) is a UNIX time, not a boot time.
EPOCH_USEC = 1e15
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
TRIPLEX_NAMES = {"TAS": "tas", "AOA": "alpha", "SSA": "beta"}
#: A boot time this far behind the newest one is a vehicle reboot, s.
REBOOT_JUMP_S = 10.0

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
        self.boot_s = math.nan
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
        # The newest boot time so far (streams interleave slightly older stamps); a big jump back
        # is a reboot and restarts the clock.
        if not t < self.boot_s - REBOOT_JUMP_S:
            self.boot_s = max(self.boot_s, t) if self.boot_s == self.boot_s else t
        else:
            self.boot_s = t

    def _untimed(self) -> float:
        # Before any boot time was seen the sample has no place on the clock: NaN, which the
        # assembler counts as dropped_no_time (IMU and ATTITUDE always carry a boot time).
        return self.boot_s

    # -- messages ---------------------------------------------------------------------------------
    def _heartbeat(self, m) -> None:
        if m.get_srcSystem() == self.system or (self.system is None and m.autopilot != 8):
            self.ardupilot = m.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA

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
        self.out.add("attitude", "ATTITUDE", self._boot_ms(m.time_boot_ms), (m.roll, m.pitch))

    def _vfr_hud(self, m) -> None:
        self.out.add("eas", "VFR_HUD", self._untimed(), m.airspeed, priority=2)

    def _airspeed(self, m) -> None:
        self.out.add("eas", f"AIRSPEED[{m.id}]", self._untimed(), m.airspeed, priority=1)

    def _aoa_ssa(self, m) -> None:
        t = self._boot_us(m.time_usec)
        self.out.add("alpha", "AOA_SSA", t, m.AOA * DEG, priority=2, estimated=self.ardupilot)
        self.out.add("beta", "AOA_SSA", t, m.SSA * DEG, priority=2, estimated=self.ardupilot)

    def _named_value_float(self, m) -> None:
        name = m.name.rstrip("\x00") if isinstance(m.name, str) else m.name.decode(errors="replace")
        kind = TRIPLEX_NAMES.get(name[:3])
        if kind is None or not name[3:].isdigit():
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

DATAFLASH_TYPES = ("IMU", "IMU2", "IMU3", "ATT", "ARSP", "ASP2", "AOA", "CTUN", "BARO", "POS", "GPS")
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
        t, roll, pitch = self._fields(m, ("Roll", "Pitch"))
        self.out.add("attitude", "ATT", t, (roll * DEG, pitch * DEG))

    def _arsp(self, m) -> None:
        colhash = m.fmt.colhash
        health = "H" if "H" in colhash else "Health" if "Health" in colhash else None
        if health is not None and not m._elements[colhash[health]]:
            self.counts["airspeed_reported_unhealthy"] = self.counts.get("airspeed_reported_unhealthy", 0) + 1
        t, airspeed = self._fields(m, ("Airspeed",))
        self.out.add("eas", f"ARSP[{self._instance(m)}]", t, airspeed, priority=1)

    def _aoa(self, m) -> None:
        t, aoa, ssa = self._fields(m, ("AOA", "SSA"))
        self.out.add("alpha", "AOA", t, aoa * DEG, priority=2, estimated=True)
        self.out.add("beta", "AOA", t, ssa * DEG, priority=2, estimated=True)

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
)


def ulog_channels(topics: list[tuple[str, int, dict]]) -> list:
    """Channels from ULog topics (each ``(name, multi_id, {field: ndarray})``, ``timestamp`` in us)."""
    import numpy as np

    from ..core.recording import Channel

    out = []

    def add(kind, label, t_us, values, priority=1):
        values = np.asarray(values, dtype=float)
        out.append(
            Channel(
                kind, label, np.asarray(t_us, dtype=float) * 1e-6, values.reshape(len(t_us), -1), priority
            )
        )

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
            add("attitude", "vehicle_attitude", t, np.stack([roll, pitch], axis=1))
        elif name == "airspeed":
            if "true_airspeed_m_s" in d:
                add("tas", f"airspeed[{multi_id}]", t, d["true_airspeed_m_s"], priority=1)
            elif "indicated_airspeed_m_s" in d:
                add("eas", f"airspeed[{multi_id}]", t, d["indicated_airspeed_m_s"], priority=1)
        elif name == "airspeed_validated" and "true_airspeed_m_s" in d:
            add("tas", "airspeed_validated", t, d["true_airspeed_m_s"], priority=2)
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
