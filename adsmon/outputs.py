"""Output files checked before any work and written atomically (a temporary file, then a rename).

:class:`Outputs` reserves each output at the start of a command: the folder is created if needed
and a temporary file is made beside the target, so an unwritable path (``/proc/x.rrd``, a folder
given for a file, a full disk's quota) fails at once, in one line naming the option, before a
long analysis. Writers write the temporary file; :meth:`Outputs.commit` renames every one into
place at the end; on any failure :meth:`Outputs.discard` removes the temporary files and the
folders it created: nothing partial is left behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class OutputError(Exception):
    """An output path that cannot be written (``str(error)`` is one line naming the option)."""


class Outputs:
    """The output files of one command, reserved up front and committed together."""

    def __init__(self) -> None:
        self._pending: list[tuple[Path, Path]] = []  # (temporary, final)
        self._staging: list[Path] = []  # temporary folders whose files go beside them
        self._made_dirs: list[Path] = []

    def file(self, path: str | Path | None, option: str) -> Path | None:
        """Reserve an output file; returns the temporary path to write (None if ``path`` is None).

        Raises
        ------
        OutputError
            ``path`` names a folder, or its folder cannot be created or written.
        """
        if path is None:
            return None
        text = str(path)
        target = Path(path)
        if text.endswith(("/", os.sep)) or target.is_dir():
            raise OutputError(f"{option} {text}: is a folder; give a file name")
        if any(final == target.resolve() for _, final in self._pending):
            raise OutputError(f"{option} {text}: the same file is given to another option")
        self._make_dirs(target.parent, option, text)
        try:
            fd, temporary = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
        except OSError as exc:
            raise OutputError(f"{option} {text}: cannot write there ({exc.strerror})") from None
        os.close(fd)
        os.chmod(temporary, 0o666 & ~_umask())  # as a plain open() would have made it
        self._pending.append((Path(temporary), target.resolve()))
        return Path(temporary)

    def staged(self, path: str | Path, option: str) -> Path:
        """Reserve an output that brings companions (``OUT.tlog`` with ``OUT.faults.json``, ...).

        Returns ``path``'s name inside a temporary folder beside it: whatever is written there
        under that name's stem is moved beside ``path`` at :meth:`commit`.
        """
        text = str(path)
        target = Path(path)
        if text.endswith(("/", os.sep)) or target.is_dir():
            raise OutputError(f"{option} {text}: is a folder; give a file name")
        self._make_dirs(target.parent, option, text)
        try:
            folder = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent))
        except OSError as exc:
            raise OutputError(f"{option} {text}: cannot write there ({exc.strerror})") from None
        self._staging.append(folder)
        return folder / target.name

    def folder(self, path: str | Path | None, option: str) -> Path | None:
        """Reserve an output folder (created if missing; files in it are reserved with :meth:`file`)."""
        if path is None:
            return None
        target = Path(path)
        if target.exists() and not target.is_dir():
            raise OutputError(f"{option} {path}: is a file; give a folder (one report per log)")
        self._make_dirs(target, option, str(path))
        if not os.access(target, os.W_OK | os.X_OK):
            raise OutputError(f"{option} {path}: cannot write in this folder")
        return target

    def _make_dirs(self, folder: Path, option: str, text: str) -> None:
        missing = []
        probe = folder
        while not probe.exists() and probe != probe.parent:
            missing.append(probe)
            probe = probe.parent
        if probe.exists() and not probe.is_dir():
            raise OutputError(f"{option} {text}: {probe} is a file, not a folder")
        try:
            for d in reversed(missing):
                d.mkdir()
                self._made_dirs.append(d)
        except OSError as exc:
            raise OutputError(f"{option} {text}: cannot create the folder {d} ({exc.strerror})") from None

    def commit(self) -> None:
        """Rename every temporary file into place (the work is done)."""
        for temporary, final in self._pending:
            if temporary.exists():
                os.replace(temporary, final)
        for folder in self._staging:
            for written in sorted(folder.iterdir()):
                os.replace(written, folder.parent / written.name)
            folder.rmdir()
        self._pending.clear()
        self._staging.clear()
        self._made_dirs.clear()

    def discard(self) -> None:
        """Remove the temporary files and the folders made for them (the work failed)."""
        for temporary, _ in self._pending:
            with contextlib.suppress(OSError):
                temporary.unlink()
        for folder in self._staging:
            shutil.rmtree(folder, ignore_errors=True)
        for d in reversed(self._made_dirs):
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty
        self._pending.clear()
        self._staging.clear()
        self._made_dirs.clear()

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
