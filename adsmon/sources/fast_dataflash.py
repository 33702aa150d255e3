"""Fast dataflash .bin reading: DFReader's indexing and reading, in numba and numpy.

pymavlink's ``DFReader_binary`` indexes the file in C and then builds a Python message object per
message asked for (about 40 us each). Here the same index is built by :func:`index_dataflash`
(the logic of pymavlink's ``dfindexer.scan_offsets``: 0xA3 0x95 headers, lengths learnt from FMT
messages as they come, a bad byte or an unknown type stepped over one byte at a time), the
wanted messages are decoded columnar with numpy structured dtypes built from the log's own FMT
messages (``DFReader.DFFormat``'s struct format, from ``DFReader.FORMAT_TO_STRUCT``; nothing
retyped), and DFReader's scaling is applied as the adapter applies it (the format character's
multiplier: divided by ``1/mult`` when it is below 1, DFReader's rule; FMTU multipliers change
DFReader's units, never its values).

The corrupt stretches DFReader reports (``bad header`` and ``unknown msg type`` lines of the
indexer; ``Skipped ... bad bytes`` lines of the sequential walk ``init_clock`` makes from the
start of the file to the first message with a ``TimeUS``) are counted the same way, so
``corrupt_stretches`` is DFReader's.

Fallback to DFReader (:func:`read_fast` returns None; ``read_dataflash`` then uses pymavlink):
pymavlink's C indexer not in use (not built, or ``PYMAVLINK_FAST_INDEX=0``), a type defined
twice differently, two types of one name, an FMT whose struct size is not its length or with a
format character DFReader does not know, a walk that meets an FMT the index did not, an FMT cut
by the end of the file, a GPS format without ``TimeUS``/``GWk``/``GMS``, no indexed GPS while the
walk meets one (DFReader's clock search then stops where that GPS's values say), a field the
adapter reads missing, or an instance column that is not an integer. Whether the installed
indexer stops at an unknown type (pymavlink 2.4.50) or steps over it (later) is asked of it once,
on a 600-byte probe (:func:`indexer_stops_on_unknown`).
"""

from __future__ import annotations

import functools
import math
import os
import struct

import numpy as np
from numba import njit
from pymavlink import DFReader

from ..core.recording import Channel, Recording
from .adapter import (
    AOA_ESTIMATE,
    ARSPD_TYPE_PARAMETERS,
    DATAFLASH_TYPES,
    DEG,
    MIN_AIRSPEED_PARAMETERS,
)

HEAD1 = 0xA3
HEAD2 = 0x95
FMT_TYPE = 0x80
#: DFReader stays silent about damage this close to the end of a file (APM logs end in garbage).
QUIET_TAIL = 528
_SECOND_INSTANCE = {"IMU2": 1, "IMU3": 2, "ASP2": 1}
_INTEGER_CODES = frozenset("bBhHiIqQM")


@njit(cache=True)
def index_dataflash(data, fmt_type, fmt_length, type_offset, length_offset, stop_on_unknown):
    """Offsets and types of every message, as pymavlink's dfindexer finds them.

    Parameters
    ----------
    data : ndarray of uint8, shape (n,)
    fmt_type, fmt_length, type_offset, length_offset : int
        The FMT message's type, length, and where its Type and Length bytes are.
    stop_on_unknown : bool
        The indexer stops at an unknown type or an FMT length under 3 (pymavlink up to 2.4.50;
        later ones step over it: :func:`indexer_stops_on_unknown` asks the installed one).

    Returns
    -------
    offsets : ndarray of int64, shape (k,)
    types : ndarray of uint8, shape (k,)
    complaints : int
        Lines the indexer prints that adsmon counts (``bad header``, ``unknown msg type``).
    unsure : bool
        An FMT header so close to the end that the C indexer reads past the file.
    """
    n = data.shape[0]
    lengths = np.zeros(256, np.int64)
    lengths[fmt_type] = fmt_length
    offsets = np.empty(n // 3 + 1, np.int64)
    types = np.empty(n // 3 + 1, np.uint8)
    k = 0
    complaints = 0
    unsure = False
    loud = n < QUIET_TAIL
    i = 0
    while i + 3 < n:
        if data[i] != HEAD1 or data[i + 1] != HEAD2:
            if loud or n - i >= QUIET_TAIL:
                complaints += 1
            i += 1
            continue
        mtype = data[i + 2]
        if mtype == fmt_type:
            if i + max(type_offset, length_offset) >= n:
                unsure = True
                break
            len_in_fmt = data[i + length_offset]
            if len_in_fmt < 3:
                if stop_on_unknown:
                    break
                i += 1
                continue
            lengths[data[i + type_offset]] = len_in_fmt
        mlen = lengths[mtype]
        if mlen == 0:
            if loud or n - i >= QUIET_TAIL:
                complaints += 1
            if stop_on_unknown:
                break
            i += 1
            continue
        offsets[k] = i
        types[k] = mtype
        k += 1
        i += mlen
    return offsets[:k], types[:k], complaints, unsure


@njit(cache=True)
def walk_to_first_time(data, lengths, has_time_us, fmt_type, stop_at_time_us, undecided):
    """DFReader's ``init_clock`` walk: message by message from the start, to the first ``TimeUS``.

    Parameters
    ----------
    lengths : ndarray of int64, shape (256,)
        Each known type's length (0: not a known type, its bytes are skipped).
    has_time_us : ndarray of bool, shape (256,)
    stop_at_time_us : bool
        DFReader found a GPS message with the modern fields and stops at the first ``TimeUS``;
        without one it walks to the end of the file unless a GPS message decides its clock.
    undecided : ndarray of bool, shape (256,)
        Types (GPS, GPS2) whose values would decide where a walk to the end stops.

    Returns
    -------
    skipped : int
        ``Skipped ... bad bytes`` lines DFReader prints on the way.
    fmt_offsets : ndarray of int64
        FMT messages the walk parsed (they must be the indexed ones).
    unsure : bool
        The walk met an ``undecided`` type.
    """
    n = data.shape[0]
    off = 0
    skipped = 0
    fmts = np.empty(256 + n // 89, np.int64)
    nf = 0
    unsure = False
    while True:
        skipping = False
        found = False
        mtype = 0
        while n - off >= 3:
            if data[off] == HEAD1 and data[off + 1] == HEAD2:
                if skipping:
                    if n - off >= QUIET_TAIL:
                        skipped += 1
                    skipping = False
                mtype = data[off + 2]
                if lengths[mtype] > 0:
                    found = True
                    break
            skipping = True
            off += 1
        if not found:
            break
        if n - (off + 3) < lengths[mtype] - 3:
            break
        if mtype == fmt_type:
            fmts[nf] = off
            nf += 1
        off += lengths[mtype]
        if stop_at_time_us and has_time_us[mtype]:
            break
        if not stop_at_time_us and undecided[mtype]:
            unsure = True
            break
    return skipped, fmts[:nf], unsure


@functools.lru_cache(maxsize=4096)
def _body_size(chars: str) -> int:
    """Bytes of a body of format ``chars`` (-1: a character DFReader does not know, it raises)."""
    try:
        return struct.calcsize("<" + "".join(DFReader.FORMAT_TO_STRUCT[c][0] for c in chars))
    except KeyError:
        return -1


@functools.lru_cache(maxsize=1)
def indexer_stops_on_unknown() -> bool | None:
    """Whether the installed dfindexer stops at an unknown type (None: DFReader will not use it).

    Asked of the indexer itself, on 600 bytes: an FMT, an unknown type near the end (where it
    prints nothing), then another FMT, which it indexes only if it goes on.
    """
    from pymavlink import dfindexer

    if not dfindexer.available or os.getenv("PYMAVLINK_FAST_INDEX", "1") != "1":
        return None
    fmt = struct.pack("<BBB4s16s64s", 0x80, 89, 0, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns")
    probe = bytearray(600)
    probe[0:89] = b"\xa3\x95\x80" + fmt[3:]
    probe[300:303] = b"\xa3\x95\x05"
    probe[303:392] = probe[0:89]
    offsets = dfindexer.build_offsets(memoryview(bytes(probe)), 0x80, 89, 3, 4, HEAD1, HEAD2)
    return len(offsets[0x80]) == 1


def _dtype(fmt) -> np.dtype:
    """A structured dtype of one DFFormat's body, from its struct format."""
    fields = []
    for name, code in zip(fmt.columns, fmt.msg_fmts, strict=True):
        s = DFReader.FORMAT_TO_STRUCT[code][0]
        if s.endswith("s"):
            fields.append((name, f"S{s[:-1]}"))
        else:
            fields.append((name, np.dtype(s).newbyteorder("<")))
    dtype = np.dtype(fields)
    if dtype.itemsize != struct.calcsize(fmt.msg_struct):
        raise ValueError(fmt.name)
    return dtype


class _Channels:
    """Channels keyed like ChannelCollector's, built from column blocks, ordered by first sample."""

    def __init__(self) -> None:
        self.blocks: dict[tuple[str, str], list] = {}
        self.priority: dict[tuple[str, str], int] = {}
        self.estimates: dict[tuple[str, str], str] = {}
        # Channels of one block each, made whole (the parameters: a thousand or more), with the
        # message number of their first sample; their keys are in no block.
        self.made: list[tuple[int, Channel]] = []

    def add(self, kind, label, index, t, values, priority=1) -> None:
        """Samples of one channel: message numbers ``index`` (n,), times ``t`` (n,) s, values (n, k)."""
        if not len(index):
            return
        key = (kind, label)
        values = np.asarray(values, float).reshape(len(index), -1)
        self.blocks.setdefault(key, []).append((np.asarray(index), np.asarray(t, float), values))
        self.priority.setdefault(key, priority)

    def channels(self) -> list[Channel]:
        for _, c in self.made:
            c.estimate = self.estimates.get((c.kind, c.label), "")
        # Made first: a PARM's parameter comes before its minimum airspeed (the sort is stable).
        out = list(self.made)
        priority, estimates = self.priority, self.estimates
        for key, blocks in self.blocks.items():
            if len(blocks) == 1:  # one message type: already in file order
                first, t, values = blocks[0][0][0], blocks[0][1], blocks[0][2]
            else:
                index = np.concatenate([b[0] for b in blocks])
                order = np.argsort(index, kind="stable")
                first = index[order[0]]
                t = np.concatenate([b[1] for b in blocks])[order]
                values = np.concatenate([b[2] for b in blocks])[order]
            channel = Channel(key[0], key[1], t, values, priority[key], estimates.get(key, ""))
            out.append((int(first), channel))
        out.sort(key=lambda c: c[0])
        return [c for _, c in out]


def _column(rec, fmt, name):
    """A field as the adapter reads it: DFReader's multiplier applied, float64 (or int)."""
    i = fmt.colhash[name]
    v = rec[name]
    mult = fmt.msg_mults[i]
    if mult is None:
        return v.astype(float) if v.dtype.kind != "S" else v
    if 0.0 < mult < 1.0:
        return v.astype(float) / (1.0 / mult)
    return v.astype(float) * mult


def _time(rec, fmt):
    if "TimeUS" in fmt.colhash:
        return rec["TimeUS"].astype(float) / 1e6
    return rec["TimeMS"].astype(float) / 1e3


_NEEDS = {
    "IMU": ("AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ"),
    "ATT": ("Roll", "Pitch"),
    "ARSP": ("Airspeed",),
    "AOA": ("AOA", "SSA"),
    "BARO": ("Press", "Temp"),
    "POS": ("Lat", "Alt"),
    "GPS": ("Status", "Lat", "Alt", "Spd", "GCrs", "VZ"),
    "PARM": ("Name", "Value"),
}
_TIMED_ALWAYS = ("IMU", "ATT", "ARSP", "AOA", "BARO", "POS", "GPS", "PARM")


def _handler(name: str) -> str:
    return {"IMU2": "IMU", "IMU3": "IMU", "ASP2": "ARSP"}.get(name, name)


def _refusal(fmt) -> str:
    kind = _handler(fmt.name)
    cols = fmt.colhash
    if len(fmt.columns) != len(fmt.msg_fmts):
        return f"{fmt.name}: {len(fmt.columns)} columns for {len(fmt.msg_fmts)} fields"
    missing = [c for c in _NEEDS.get(kind, ()) if c not in cols]
    if kind in _TIMED_ALWAYS or (kind == "CTUN" and "E2T" in cols) or (kind == "STAT" and "isFlying" in cols):
        if "TimeUS" not in cols and "TimeMS" not in cols:
            missing.append("TimeUS")
    if missing:
        return f"{fmt.name} has no {', '.join(missing)}"
    if (
        "I" in cols
        and fmt.msg_fmts[cols["I"]] not in _INTEGER_CODES
        and kind in ("IMU", "ARSP", "BARO", "GPS")
    ):
        return f"{fmt.name}.I is not an integer"
    return ""


def read_fast(path, data: np.ndarray) -> Recording | None:  # noqa: C901 - the adapter's handlers, columnar
    """The Recording ``read_dataflash`` builds through DFReader, or None to let DFReader read it."""
    builtin = DFReader.DFFormat(0x80, "FMT", 89, "BBnNZ", "Type,Length,Name,Format,Columns")
    offset = 3
    where = {}
    for col, code in zip(builtin.columns, builtin.format, strict=True):
        where[col] = offset
        offset += struct.calcsize(DFReader.FORMAT_TO_STRUCT[code][0])
    stops = indexer_stops_on_unknown()
    if stops is None:
        return None
    offsets, types, complaints, unsure = index_dataflash(
        data, FMT_TYPE, builtin.len, where["Type"], where["Length"], stops
    )
    if unsure:
        return None
    n = len(data)
    formats = {FMT_TYPE: builtin}
    seen: dict[int, tuple] = {}
    name_to_id: dict[str, int] = {}
    lengths = np.zeros(256, np.int64)
    lengths[FMT_TYPE] = builtin.len
    has_time_us = np.zeros(256, np.bool_)
    fmt_offsets = offsets[types == FMT_TYPE]
    null_term = DFReader.null_term
    if len(fmt_offsets) and fmt_offsets[-1] + builtin.len > n:
        return None  # DFReader stops parsing FMTs there; the rest of the index disagrees
    # The FMT bodies as columns of the builtin FMT's own struct (numpy drops the char fields'
    # trailing NULs; null_term cuts at the first NUL anyway).
    fmt_dtype = _dtype(builtin)
    bodies = _gather(data, fmt_offsets + 3, fmt_dtype.itemsize).view(fmt_dtype).ravel().tolist()
    for elements in bodies:
        ftype = elements[0]
        spec = (elements[1], null_term(elements[2]), null_term(elements[3]), null_term(elements[4]))
        if seen.setdefault(ftype, spec) != spec:
            return None
        flen, name, chars, columns = spec
        if _body_size(chars) != flen - 3 or name_to_id.get(name, ftype) != ftype:
            return None  # DFReader would raise, or fail to parse, or read another type
        name_to_id[name] = ftype
        lengths[ftype] = flen
        has_time_us[ftype] = "TimeUS" in columns.split(",")
        if name in DATAFLASH_TYPES or name == "GPS" or ftype == FMT_TYPE:
            formats[ftype] = DFReader.DFFormat(ftype, name, flen, chars, columns)
    if FMT_TYPE in seen and seen[FMT_TYPE][:3] != (builtin.len, "FMT", "BBnNZ"):
        return None
    # DFReader's clock search: with a GPS message that has the modern fields, its walk stops at
    # the first TimeUS; with none at all it walks the whole file (a GPS met on the way would
    # decide by its values: declined); an old GPS format: declined.
    gps = formats.get(name_to_id.get("GPS", -1))
    gps_at = offsets[types == name_to_id["GPS"]] if gps is not None else offsets[:0]
    if len(gps_at) and not {"TimeUS", "GWk", "GMS"} <= set(gps.colhash):
        return None
    if len(gps_at) and gps_at[0] + gps.len > n:
        return None
    undecided = np.zeros(256, np.bool_)
    for name in ("GPS", "GPS2"):
        if name in name_to_id:
            undecided[name_to_id[name]] = True
    skipped, walked_fmts, unsure = walk_to_first_time(
        data, lengths, has_time_us, FMT_TYPE, len(gps_at) > 0, undecided
    )
    if unsure or not np.isin(walked_fmts, fmt_offsets).all():
        return None

    # What recv_match returns: the wanted types' messages in file order, up to the first one the
    # end of the file cuts (DFReader then returns None and the reading stops).
    wanted = [name_to_id[t] for t in DATAFLASH_TYPES if t in name_to_id]
    for ftype in wanted:
        why = _refusal(formats[ftype])
        if why:
            return None
    want = np.zeros(256, np.bool_)
    want[wanted] = True
    pick = want[types]
    offs = offsets[pick]
    typs = types[pick]
    ends = offs + lengths[typs]
    cut = np.flatnonzero(ends > n)
    if len(cut):
        offs, typs = offs[: cut[0]], typs[: cut[0]]
    out = _Channels()
    counts: dict[str, int] = {}
    aoa_first = None
    for ftype in wanted:
        fmt = formats[ftype]
        index = np.flatnonzero(typs == ftype)
        if not len(index):
            continue
        dtype = _dtype(fmt)
        rows = _gather(data, offs[index] + 3, dtype.itemsize)
        rec = rows.view(dtype).ravel()
        kind = _handler(fmt.name)
        cols = fmt.colhash
        instance = (
            rec["I"].astype(np.int64) if "I" in cols else np.full(len(rec), _SECOND_INSTANCE.get(fmt.name, 0))
        )
        if kind == "IMU":
            t = _time(rec, fmt)
            v = np.column_stack([_column(rec, fmt, c) for c in _NEEDS["IMU"]])
            for i in _distinct(instance):
                sel = instance == i
                out.add("imu", f"IMU[{i}]", index[sel], t[sel], v[sel])
        elif kind == "ATT":
            t = _time(rec, fmt)
            yaw = _column(rec, fmt, "Yaw") * DEG if "Yaw" in cols else np.full(len(rec), np.nan)
            v = np.column_stack([_column(rec, fmt, "Roll") * DEG, _column(rec, fmt, "Pitch") * DEG, yaw])
            out.add("attitude", "ATT", index, t, v)
        elif kind == "ARSP":
            health = "H" if "H" in cols else "Health" if "Health" in cols else None
            if health is not None:
                unhealthy = int(np.count_nonzero(rec[health] == 0))
                if unhealthy:
                    counts["airspeed_reported_unhealthy"] = (
                        counts.get("airspeed_reported_unhealthy", 0) + unhealthy
                    )
            t = _time(rec, fmt)
            v = _column(rec, fmt, "Airspeed")
            for i in _distinct(instance):
                sel = instance == i
                out.add("eas", f"ARSP[{i}]", index[sel], t[sel], v[sel], priority=1)
        elif kind == "AOA":
            t = _time(rec, fmt)
            aoa_first = index[0] if aoa_first is None else min(aoa_first, index[0])
            out.add("alpha", "AOA", index, t, _column(rec, fmt, "AOA") * DEG, priority=2)
            out.add("beta", "AOA", index, t, _column(rec, fmt, "SSA") * DEG, priority=2)
        elif kind == "STAT" and "isFlying" in cols:
            flying = _column(rec, fmt, "isFlying")
            out.add("landed", "STAT", index, _time(rec, fmt), np.where(flying != 0, 0.0, 1.0))
        elif kind == "CTUN" and "E2T" in cols:
            e2t = _column(rec, fmt, "E2T")
            sel = e2t != 0  # NaN is truthy, as in the adapter
            out.add("eas2tas", "CTUN", index[sel], _time(rec, fmt)[sel], e2t[sel])
        elif kind == "BARO":
            sel = instance == 0
            t = _time(rec, fmt)
            v = np.column_stack([_column(rec, fmt, "Press"), _column(rec, fmt, "Temp") + 273.15])
            out.add("pressure", "BARO[0]", index[sel], t[sel], v[sel])
        elif kind == "POS":
            v = np.column_stack([_column(rec, fmt, "Lat") * DEG, _column(rec, fmt, "Alt")])
            out.add("position", "POS", index, _time(rec, fmt), v, priority=1)
        elif kind == "GPS":
            t = _time(rec, fmt)
            status = _column(rec, fmt, "Status")
            sel = (status >= 3) & (instance == 0)
            lat, alt = _column(rec, fmt, "Lat")[sel], _column(rec, fmt, "Alt")[sel]
            out.add("position", "GPS", index[sel], t[sel], np.column_stack([lat * DEG, alt]), priority=2)
            # math.cos/sin as the adapter: numpy's may differ in the last bit
            spd = _column(rec, fmt, "Spd")[sel].tolist()
            crs = _column(rec, fmt, "GCrs")[sel].tolist()
            vz = _column(rec, fmt, "VZ")[sel].tolist()
            vel = [
                (s * math.cos(c * DEG), s * math.sin(c * DEG), d)
                for s, c, d in zip(spd, crs, vz, strict=True)
            ]
            out.add("velocity", "GPS", index[sel], t[sel], np.array(vel, float).reshape(-1, 3))
        elif kind == "PARM":
            _parameters(out, index, _time(rec, fmt), rec, fmt)
    if aoa_first is not None:
        reason = AOA_ESTIMATE.replace("AHRS", "AHRS (AOA message)")
        out.estimates[("alpha", "AOA")] = reason
        out.estimates[("beta", "AOA")] = reason
    counts["messages"] = len(offs)
    notes = []
    corrupt = int(complaints) + int(skipped)
    if corrupt:
        counts["corrupt_stretches"] = corrupt
        notes.append(f"{corrupt} corrupt stretches of the file were skipped")
    return Recording(str(path), "dataflash", out.channels(), counts, notes)


def _parameters(out: _Channels, index, t, rec, fmt) -> None:
    """PARM: one channel per name (ARSPD_TYPE decides what ARSP is), grouped in bulk.

    A log holds a thousand parameters or more, most logged once: the rows are sorted by name
    once and each channel is a slice, not arrays built message by message.
    """
    values = _column(rec, fmt, "Value")
    raw_names, row_raw = np.unique(rec["Name"], return_inverse=True)
    row_raw = row_raw.ravel()
    raws = raw_names.tolist()  # numpy drops the trailing NULs
    group_of_name: dict[str, int] = {}
    try:
        # Usually: no NUL inside a name and all UTF-8, so each distinct raw name is a name; one
        # decode of them all joined by NULs (a NUL is no part of a multi-byte character).
        joined = b"\0".join(raws)
        if joined.count(b"\0") != len(raws) - 1:
            raise UnicodeDecodeError("utf-8", b"", 0, 0, "a NUL inside a name")
        group_of_name = dict(zip(joined.decode("utf-8").split("\0"), range(len(raws))))
        row_group = row_raw
    except UnicodeDecodeError:
        group_of_name = {}
        raw_group = np.empty(len(raws), np.int64)
        for r, name_raw in enumerate(raws):
            try:
                name = name_raw.decode("utf-8")
            except UnicodeDecodeError:
                name = name_raw.decode("ISO-8859-1")
            raw_group[r] = group_of_name.setdefault(name.partition("\0")[0], len(group_of_name))  # null_term
        row_group = raw_group[row_raw]
    order = np.argsort(row_group, kind="stable")  # file order within a name
    starts = np.searchsorted(row_group[order], np.arange(len(group_of_name) + 1))
    index_sorted, t_sorted = np.asarray(index)[order], np.asarray(t, float)[order]
    values_sorted = values[order].reshape(-1, 1)
    bounds = starts.tolist()
    first = index_sorted.tolist()
    # One PARM type per log, so each name's channel is one slice: made whole here.
    out.made.extend(
        (first[a], Channel("parameter", name, t_sorted[a:b], values_sorted[a:b]))
        for name, a, b in zip(group_of_name, bounds, bounds[1:])
    )
    for name in (*ARSPD_TYPE_PARAMETERS, *MIN_AIRSPEED_PARAMETERS):
        g = group_of_name.get(name)
        if g is None:
            continue
        a, b = bounds[g], bounds[g + 1]
        if name in ARSPD_TYPE_PARAMETERS:  # the last value logged decides
            label = ("eas", f"ARSP[{ARSPD_TYPE_PARAMETERS.index(name)}]")
            if values_sorted[b - 1, 0] == 0:
                out.estimates[label] = f"{name} = 0: no airspeed sensor configured"
            else:
                out.estimates.pop(label, None)
        else:
            sel = values_sorted[a:b, 0] > 0
            rank = MIN_AIRSPEED_PARAMETERS[name]
            out.add(
                "min_airspeed",
                name,
                index_sorted[a:b][sel],
                t_sorted[a:b][sel],
                values_sorted[a:b][sel],
                rank,
            )


def _gather(data, starts, size):
    """Rows of ``size`` bytes from ``data`` at ``starts``: shape (len(starts), size).

    One take of the rows of a window view (each row ``size`` bytes on from the next byte), which
    numpy copies row by row in C.
    """
    windows = np.lib.stride_tricks.as_strided(
        data,
        shape=(max(len(data) - size + 1, 0), size),
        strides=(data.strides[0], data.strides[0]),
        writeable=False,
    )
    return windows[starts]


def _distinct(values: np.ndarray) -> list[int]:
    """The distinct values of an integer column, ascending (``np.unique`` sorts: slower)."""
    if len(values) and 0 <= values.min() and values.max() < 1 << 16:
        return np.flatnonzero(np.bincount(values)).tolist()
    return np.unique(values).tolist()


def warm_up() -> None:
    """Load (or compile) the indexer and the walk: before a read's stall guard (see
    :func:`adsmon.sources.fast_mavlink.warm_up`)."""
    empty = np.zeros(0, np.uint8)
    index_dataflash(empty, FMT_TYPE, 89, 3, 4, True)
    walk_to_first_time(
        empty, np.zeros(256, np.int64), np.zeros(256, np.bool_), FMT_TYPE, True, np.zeros(256, np.bool_)
    )
