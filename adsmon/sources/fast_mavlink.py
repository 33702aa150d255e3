"""Fast .tlog reading: pymavlink's own parsing, byte for byte, in a numba-compiled scanner.

pymavlink's ``mavlogfile`` decodes every frame of a log in Python (about 75 us a frame) even when
only a few message types are wanted. :func:`scan_tlog` walks the file instead with exactly the
state machine of ``mavlogfile.recv_msg`` and the dialect's ``MAVLink.__parse_char_legacy`` with
``robust_parsing`` (the 8-byte big-endian receive stamp read before each message, the stamp
re-synchronisation after a BAD_DATA, ``bytes_needed`` reads, a bad prefix skipped to the next
0xFE/0xFD, MAVLink 1 and 2 headers, signed frames, the X.25 CRC with the message's
``crc_extra``, MAVLink 2 payloads zero-truncated on the wire padded back with zeros). So the
frames it finds good, and the BAD_DATA stretches it counts, are pymavlink's, also in a corrupt
file, where the stamp bytes and a broken frame's bytes interleave.

Message layouts come from the pymavlink dialect module pymavlink itself would use for the file
(:func:`dialect_for`): the message classes' ``crc_extra``, ``unpacker`` (wire-order struct
format), ``ordered_fieldnames`` and ``fieldnames``; nothing here is typed by hand. The wanted
messages' payloads are decoded columnar (a numpy structured dtype from the struct format,
little-endian) and handed to the same :class:`~adsmon.sources.adapter.MavlinkAdapter` as a
:class:`FrameTable`: the frequent types a column at a time, the others as light message objects
with pymavlink's attributes (:meth:`~adsmon.sources.adapter.MavlinkAdapter.feed_table`), so the
Recording is the one the pymavlink path builds.

Fallback to pymavlink (``read_tlog`` decides; :func:`fast_path_refusal` says why): the
``MAV_IGNORE_CRC`` environment variable set, a wanted message with array fields (none of
adsmon's today), or the dialect module missing.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import re

import numpy as np
from numba import njit
from pymavlink import mavutil

from .adapter import REBOOT_JUMP_S, boot_clock

#: pymavlink's robust tlog reader re-synchronises a receive stamp further than this from the last
#: good one after a BAD_DATA (mavlogfile.scan_timestamp: 3 days), s.
STAMP_RESYNC_S = 3 * 24 * 60 * 60
MARKER_V1 = 0xFE
MARKER_V2 = 0xFD
SIGNATURE_LEN = 13


@njit(cache=True)
def _x25(buf, start, stop, extra):
    """X.25 CRC (CRC-16/MCRF4XX) of ``buf[start:stop]`` followed by the ``extra`` byte."""
    crc = 0xFFFF
    for i in range(start, stop + 1):
        b = int(buf[i]) if i < stop else extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def scan_tlog(data, crc_extra, wanted, switch_on_v2, first_stamp):  # noqa: C901 - one state machine
    """Walk a tlog as pymavlink's robust ``mavlogfile`` reader does; keep the wanted good frames.

    Parameters
    ----------
    data : ndarray of uint8, shape (n,)
        The whole file.
    crc_extra : ndarray of int16, shape (m,)
        ``crc_extra`` per message id of the dialect, -1 for an id it does not know.
    wanted : ndarray of bool, shape (m,)
        Message ids whose good frames are kept.
    switch_on_v2 : bool
        pymavlink starts a new parser (empty buffer, zero counters) when the first chunk it reads
        that starts with a marker starts with 0xFD (``auto_mavlink_version``, only while the
        process is not on MAVLink 2 yet).
    first_stamp : float
        The reader's receive stamp before the first one is read (pymavlink: the wall clock), s.

    Returns
    -------
    msgid, sysid : ndarray of int32, shape (k,)
        Each kept frame's message id and source system, in file order.
    start, length : ndarray of int64, shape (k,)
        Where each kept payload is in ``store`` (its wire length, at most the message's size).
    store : ndarray of uint8
        The kept payloads, back to back.
    counts : ndarray of int64, shape (4,)
        BAD_DATA messages returned, packets received (good, unknown and bad), receive errors,
        and 1 if the MAVLink 2 switch happened.
    """
    n = data.shape[0]
    n_max = n // 8 + 8
    out_id = np.empty(n_max, np.int32)
    out_sys = np.empty(n_max, np.int32)
    out_start = np.empty(n_max, np.int64)
    out_len = np.empty(n_max, np.int64)
    store = np.empty(n + 256, np.uint8)
    stored = 0
    kept = 0
    buf = np.empty(2048, np.uint8)
    bi = 0
    be = 0
    expected = 8
    first_byte = True
    switched = 0
    received = 0
    errors = 0
    bad = 0
    last_ts = 0.0
    have_last = False
    last_bad = False
    stamp = first_stamp
    pos = 0
    m_ids = crc_extra.shape[0]
    while True:
        # pre_message: the 8-byte big-endian receive stamp (us); a short read consumes the rest.
        if n - pos >= 8:
            tusec = np.uint64(0)
            for k in range(8):
                tusec = (tusec << np.uint64(8)) | np.uint64(data[pos + k])
            pos += 8
            t = float(tusec) * 1.0e-6
            if have_last and last_bad and abs(t - last_ts) > STAMP_RESYNC_S:
                while True:
                    t = float(tusec) * 1.0e-6
                    if abs(t - last_ts) <= STAMP_RESYNC_S:
                        break
                    if pos >= n:
                        break
                    tusec = (tusec << np.uint64(8)) | np.uint64(data[pos])
                    pos += 1
            stamp = t
        else:
            pos = n
        done = False
        while True:
            need = expected - (be - bi)
            if need <= 0:
                need = 1
            take = min(need, n - pos)
            if first_byte and take > 0:
                c = data[pos]
                if c == MARKER_V1 or c == MARKER_V2:  # auto_mavlink_version
                    first_byte = False
                    if c == MARKER_V2 and switch_on_v2:
                        switched = 1
                        bi = 0
                        be = 0
                        expected = 8
                        received = 0
                        errors = 0
            if be + take > buf.shape[0]:
                buf[: be - bi] = buf[bi:be].copy()
                be -= bi
                bi = 0
            buf[be : be + take] = data[pos : pos + take]
            be += take
            pos += take
            # __parse_char_legacy: 0 nothing, 1 BAD_DATA, 2 a message (kept or not)
            kind = 0
            blen = be - bi
            header_len = 10 if blen >= 1 and buf[bi] == MARKER_V2 else 6
            if blen >= 1 and buf[bi] != MARKER_V1 and buf[bi] != MARKER_V2:
                bi += 1
                while be - bi >= 1 and buf[bi] != MARKER_V1 and buf[bi] != MARKER_V2:
                    bi += 1
                expected = header_len + 2
                errors += 1
                kind = 1
            else:
                magic = 0
                incompat = 0
                if blen >= 3:
                    magic = int(buf[bi])
                    expected = int(buf[bi + 1])
                    incompat = int(buf[bi + 2])
                    if magic == MARKER_V2 and (incompat & 1):
                        expected += SIGNATURE_LEN
                    expected += header_len + 2
                if expected >= header_len + 2 and blen >= expected:
                    f0 = bi
                    flen = expected
                    bi += expected
                    expected = header_len + 2
                    if magic == MARKER_V2 and (incompat & 0xFE) != 0:
                        errors += 1
                        kind = 1
                    else:
                        # decode(): header, then the CRC with crc_extra (unknown ids: no CRC)
                        if buf[f0] != MARKER_V1:
                            hl = 10
                            sysid = int(buf[f0 + 5])
                            msgid = int(buf[f0 + 7]) | (int(buf[f0 + 8]) << 8) | (int(buf[f0 + 9]) << 16)
                            sig = SIGNATURE_LEN if (int(buf[f0 + 2]) & 1) else 0
                        else:
                            hl = 6
                            sysid = int(buf[f0 + 3])
                            msgid = int(buf[f0 + 5])
                            sig = 0
                        kind = 2
                        if msgid < m_ids and crc_extra[msgid] >= 0:
                            crc_at = f0 + flen - 2 - sig
                            crc = int(buf[crc_at]) | (int(buf[crc_at + 1]) << 8)
                            if crc != _x25(buf, f0 + 1, crc_at, int(crc_extra[msgid])):
                                errors += 1
                                kind = 1
                            elif wanted[msgid]:
                                plen = crc_at - (f0 + hl)
                                store[stored : stored + plen] = buf[f0 + hl : crc_at]
                                out_id[kept] = msgid
                                out_sys[kept] = sysid
                                out_start[kept] = stored
                                out_len[kept] = plen
                                stored += plen
                                kept += 1
                                if stored + 300 > store.shape[0]:
                                    grown = np.empty(store.shape[0] * 2, np.uint8)
                                    grown[:stored] = store[:stored]
                                    store = grown
            if kind != 0:
                received += 1
            if bi == be:
                bi = 0
                be = 0
            if kind != 0:
                # post_message: the stamp of the last message that was not BAD_DATA
                if kind == 2:
                    last_ts = stamp
                    have_last = True
                last_bad = kind == 1
                if kind == 1:
                    bad += 1
                break
            if take == 0:
                done = True
                break
        if done:
            break
    counts = np.empty(4, np.int64)
    counts[0] = bad
    counts[1] = received
    counts[2] = errors
    counts[3] = switched
    return out_id[:kept], out_sys[:kept], out_start[:kept], out_len[:kept], store[:stored], counts


@njit(cache=True)
def gather_payloads(store, start, length, rows, size):
    """Copy the payloads ``rows`` into an (len(rows), size) array, zero-padded or cut to ``size``."""
    out = np.zeros((rows.shape[0], size), np.uint8)
    for r in range(rows.shape[0]):
        j = rows[r]
        m = min(length[j], size)
        out[r, :m] = store[start[j] : start[j] + m]
    return out


_STRUCT_TO_NUMPY = {
    "b": "i1",
    "B": "u1",
    "h": "<i2",
    "H": "<u2",
    "i": "<i4",
    "I": "<u4",
    "q": "<i8",
    "Q": "<u8",
    "f": "<f4",
    "d": "<f8",
    "c": "S1",
}


def payload_dtype(cls) -> np.dtype:
    """A numpy structured dtype of a pymavlink message class's payload, from its own struct format.

    Fields are named by ``ordered_fieldnames`` (wire order); a ``char[N]`` field is ``SN``.
    """
    codes = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<"))
    fields = []
    for (count, code), name in zip(codes, cls.ordered_fieldnames, strict=True):
        if code == "s":
            fields.append((name, f"S{int(count)}"))
        elif count and int(count) != 1:
            raise ValueError(f"{cls.msgname}: array field {name}")
        else:
            fields.append((name, _STRUCT_TO_NUMPY[code]))
    dtype = np.dtype(fields)
    if dtype.itemsize != cls.unpacker.size:
        raise ValueError(f"{cls.msgname}: {dtype.itemsize} bytes, struct says {cls.unpacker.size}")
    return dtype


def dialect_for(first_marker: int | None):
    """The dialect module pymavlink's reader would decode this file with, and whether it switches.

    ``mavutil.mavlink`` is the process's dialect: MAVLink 1 unless ``MAVLINK20`` is set, which
    pymavlink sets for the whole process when a file or link first starts with a 0xFD frame.
    """
    current = mavutil.mavlink
    on_v2 = current.WIRE_PROTOCOL_VERSION == "2.0"
    if on_v2 or first_marker != MARKER_V2:
        return current, False
    name = current.__name__.rsplit(".", 1)[-1]
    module = __import__(f"pymavlink.dialects.v20.{name}", fromlist=["MAVLink"])
    return module, True


def first_marker(data: np.ndarray) -> int | None:
    """The first byte of the first chunk pymavlink reads that starts with a marker.

    The first chunk read starts right after the first 8-byte stamp; a clean log starts a frame
    there. Anything else (a corrupt start) is left to pymavlink's own switching: None.
    """
    if data.shape[0] > 8 and data[8] in (MARKER_V1, MARKER_V2):
        return int(data[8])
    return None


def fast_path_refusal(data: np.ndarray, wanted_names) -> str:
    """Why the fast path would not give pymavlink's answer for this file (empty: it will)."""
    if os.environ.get("MAV_IGNORE_CRC"):
        return "MAV_IGNORE_CRC is set"
    if data.shape[0] > 8 and first_marker(data) is None and mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        # pymavlink may switch dialects part-way in, on whichever chunk first starts with a marker.
        return "the log does not start with a MAVLink frame"
    module, _ = dialect_for(first_marker(data))
    for name in wanted_names:
        msgid = getattr(module, f"MAVLINK_MSG_ID_{name}", None)
        if msgid is None:
            continue
        try:
            payload_dtype(module.mavlink_map[msgid])
        except (ValueError, KeyError) as exc:
            return str(exc)
    return ""


class FastMessage:
    """A decoded message with what :class:`~adsmon.sources.adapter.MavlinkAdapter` reads of one.

    The same field attributes as the pymavlink class (``vars()`` holds exactly its fields), with
    ``get_type`` and ``get_srcSystem``: the type and the sending system are attributes of a
    subclass per both (:func:`message_class`), so that a message is only its field dict.
    """

    __slots__ = ("__dict__",)
    _type = ""
    _src = 0

    def get_type(self) -> str:
        return self._type

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return self._src


@functools.cache
def message_class(mtype: str, src: int) -> type:
    """The :class:`FastMessage` subclass of messages of type ``mtype`` from system ``src``."""
    return type(f"Fast{mtype}", (FastMessage,), {"__slots__": (), "_type": mtype, "_src": src})


def tables(module, wanted_names):
    """``crc_extra`` and ``wanted`` per message id, and the wanted classes by id, from a dialect."""
    size = max(module.mavlink_map) + 1
    crc_extra = np.full(size, -1, np.int16)
    for msgid, cls in module.mavlink_map.items():
        crc_extra[msgid] = cls.crc_extra
    wanted = np.zeros(size, np.bool_)
    classes = {}
    for name in wanted_names:
        msgid = getattr(module, f"MAVLINK_MSG_ID_{name}", None)
        if msgid is not None and msgid in module.mavlink_map:
            wanted[msgid] = True
            classes[msgid] = module.mavlink_map[msgid]
    return crc_extra, wanted, classes


def _decode(raw: bytes) -> str:
    """A char field as the generated classes decode it (up to the first NUL, ASCII)."""
    return raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")


def _decodes_strings_as_generated(cls, dtype) -> bool:
    """Whether ``cls`` decodes its char fields as :func:`_decode` (checked on a probe message)."""
    probe = {}
    for name in cls.ordered_fieldnames:
        probe[name] = b"ab\xffc\x00d"[: dtype[name].itemsize] if dtype[name].kind == "S" else 0
    m = cls(*(probe[f] for f in cls.fieldnames))
    return all(
        getattr(m, name) == (_decode(value) if isinstance(value, bytes) else value)
        for name, value in probe.items()
    )


def _objects(module, mid, cls, rows, sysid, raw) -> list:
    """Message objects of one class, fields as pymavlink decodes them (``raw``: their payloads)."""
    dtype = raw.dtype
    names = cls.ordered_fieldnames
    strings = [i for i, name in enumerate(names) if dtype[name].kind == "S"]
    values = raw.tolist()
    if strings and not _decodes_strings_as_generated(cls, dtype):
        # A class that decodes its char fields otherwise: its own constructor, message by message.
        order = [names.index(f) for f in cls.fieldnames]
        out = []
        for r, row in zip(rows.tolist(), values, strict=True):
            m = cls(*(row[i] for i in order))
            m._header = module.MAVLink_header(mid, srcSystem=int(sysid[r]))
            out.append(m)
        return out
    if strings:
        values = [list(row) for row in values]
        for row in values:
            for i in strings:
                row[i] = _decode(row[i])
    # The field dicts are built in C (map), the loop only wraps them.
    fields = map(dict, map(zip, itertools.repeat(names), values))
    make, mtype = object.__new__, cls.msgname
    out = []
    for d, src in zip(fields, sysid[rows].tolist()):
        m = make(message_class(mtype, src))
        m.__dict__ = d
        out.append(m)
    return out


class FrameTable:
    """A scan's kept frames by message type, for :meth:`MavlinkAdapter.feed_table
    <adsmon.sources.adapter.MavlinkAdapter.feed_table>`: columns, or message objects.

    Parameters
    ----------
    module
        The pymavlink dialect module the frames were scanned with.
    classes : dict
        The wanted message classes by message id (:func:`tables`).
    scan : tuple
        What :func:`scan_tlog` returned.

    Attributes
    ----------
    src : ndarray of int32, shape (k,)
        Each frame's sending system, in file order (a frame's row is its place in the file).
    """

    def __init__(self, module, classes, scan) -> None:
        self._module = module
        self._classes = classes
        self._msgid, self.src, self._start, self._length, self._store, _ = scan
        self._ids = {cls.msgname: (mid, cls) for mid, cls in classes.items()}
        present = np.unique(self._msgid).tolist()
        self._rows = {
            cls.msgname: np.flatnonzero(self._msgid == mid) for mid, cls in classes.items() if mid in present
        }

    def __len__(self) -> int:
        return len(self._msgid)

    def part(self, first: int, end: int) -> FrameTable:
        """The frames of rows ``first`` to ``end`` (excluded), as a table of their own (rows from 0)."""
        scan = (self._msgid[first:end], self.src[first:end], self._start[first:end], self._length[first:end])
        return FrameTable(self._module, self._classes, (*scan, self._store, None))

    def types(self) -> list[str]:
        """The message types present."""
        return list(self._rows)

    def rows(self, mtype: str) -> np.ndarray:
        """Rows (file order, int64, shape (m,)) of the frames of one type; empty if there are none."""
        return self._rows.get(mtype, np.zeros(0, np.int64))

    def _raw(self, mtype: str) -> np.ndarray:
        mid, cls = self._ids[mtype]
        dtype = payload_dtype(cls)
        return (
            gather_payloads(self._store, self._start, self._length, self.rows(mtype), dtype.itemsize)
            .view(dtype)
            .ravel()
        )

    def columns(self, mtype: str) -> np.ndarray | None:
        """One type's payloads as a structured array (fields by name, wire types), shape (m,).

        None when its class decodes char fields otherwise than :meth:`text` (message objects then).
        """
        mid, cls = self._ids[mtype]
        raw = self._raw(mtype)
        if any(raw.dtype[name].kind == "S" for name in raw.dtype.names) and not _decodes_strings_as_generated(
            cls, raw.dtype
        ):
            return None
        return raw

    @staticmethod
    def text(raw: bytes) -> str:
        """A char field of :meth:`columns` as the message objects hold it."""
        return _decode(raw)

    def messages(self, mtype: str) -> list:
        """One type's frames as message objects (pymavlink's attributes), in :meth:`rows` order."""
        mid, cls = self._ids[mtype]
        return _objects(self._module, mid, cls, self.rows(mtype), self.src, self._raw(mtype))


def warm_up() -> None:
    """Load (or, with an empty numba cache, compile) the scanner: before a read's stall guard.

    Compiling takes several seconds of CPU without reading a byte; the guard would take it
    for a stuck parser.
    """
    empty = np.zeros(0, np.uint8)
    scan = scan_tlog(empty, np.full(1, -1, np.int16), np.zeros(1, np.bool_), False, 0.0)
    gather_payloads(scan[4], scan[2], scan[3], np.zeros(0, np.int64), 1)
    boot_clock(np.zeros(0), math.nan, 0, REBOOT_JUMP_S)
