"""Reading a file a diagram names (the diagram itself, a subsystem, a table): regular files only,
of bounded size, decoded as UTF-8 with the position of the first byte that is not.

    data = read_bytes("diagrams/maglev_pid.yaml")     # SourceFileError: what / why / fix
    text = decode_utf8(data)                          # SourceFileError with line and column
"""

from __future__ import annotations

import codecs
import os
import re
import stat

MAX_FILE_BYTES = 64 * 2**20   # a diagram, subsystem or table file larger than this is refused
MAX_RUN_BYTES = 2**30         # a run's log read back (gflow plot, compare, metrics)
QUOTED_CHARS = 60             # how much of a file's text a message quotes

# what YAML allows in a file (yaml.reader.Reader.NON_PRINTABLE): tab, newlines and printable characters
NOT_PRINTABLE_RE = re.compile("[^\x09\x0A\x0D\x20-\x7E\x85\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010ffff]")
BOMS = ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
        (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16"))
CONTROL_NAMES = {0: "NUL", 0x1B: "ESC", 0x7F: "DEL", 0xFEFF: "a byte order mark", 0xFFFE: "a reversed byte order mark"}


class SourceFileError(Exception):
    """A file that cannot be read as text: what, why, fix, and where in it (line, col; 0: the file)."""

    def __init__(self, what: str, why: str = "", fix: str = "", line: int = 0, col: int = 0):
        super().__init__(what)
        self.what, self.why, self.fix, self.line, self.col = what, why, fix, line, col


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_regular(path: str, limit: int = MAX_FILE_BYTES, what: str = "file") -> None:
    """SourceFileError unless path is a regular file of at most limit bytes; FileNotFoundError when there is none."""
    try:
        st = os.stat(path)  # before opening: opening a FIFO waits for a writer
    except FileNotFoundError:
        raise
    except OSError as e:
        raise SourceFileError(f"cannot read the {what} '{path}': {e.strerror}", fix=_fix_for(e)) from None
    if not stat.S_ISREG(st.st_mode):
        kind = _kind(st.st_mode)
        example = f", e.g. '{os.path.join(path, 'NAME.yaml')}'" if "diagram" in what else ""
        fix = "name a file in it" + example if stat.S_ISDIR(st.st_mode) else "name a regular file"
        raise SourceFileError(f"the {what} '{path}' is {kind}, not a file", why="gflow reads regular files only",
                              fix=fix)
    if st.st_size > limit:
        raise _too_large(path, what, st.st_size, limit)


def read_bytes(path: str, limit: int = MAX_FILE_BYTES, what: str = "file") -> bytes:
    """The bytes of a regular file of at most limit bytes; FileNotFoundError when there is none."""
    check_regular(path, limit, what)
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)  # a file that grows while read (or reports no size) stops here
    except OSError as e:
        raise SourceFileError(f"cannot read the {what} '{path}': {e.strerror}", fix=_fix_for(e)) from None
    if len(data) > limit:
        raise _too_large(path, what, None, limit)
    return data


def _too_large(path: str, what: str, size: int | None, limit: int) -> SourceFileError:
    shown = f"{size / 2**20:.1f} MiB" if size is not None else "more than that"
    return SourceFileError(f"the {what} '{path}' is too large ({shown})",
                           why=f"gflow reads such files up to {limit // 2**20} MiB (docs/format.md, Limits)",
                           fix="split it, or check that the path names the file you meant")


def _fix_for(e: OSError) -> str:
    if isinstance(e, PermissionError):
        return "check the file's permissions"
    return "check the path"


def decode_utf8(data: bytes, what: str = "diagram file") -> str:
    """data as text: UTF-8 (a UTF-8 byte order mark is allowed), only characters YAML allows."""
    for bom, name in BOMS:
        if data.startswith(bom):
            raise SourceFileError(f"the file is {name} text, not UTF-8", line=1, col=1,
                                  why=f"it starts with the {name} byte order mark "
                                      + " ".join(f"0x{b:02X}" for b in bom) + f"; gflow reads a {what} as UTF-8",
                                  fix="save it as UTF-8 (e.g. iconv -f " + name + " -t UTF-8)")
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8):]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _not_utf8(data, e.start, what) from None
    check_printable(text, what, utf16=data.count(b"\x00") * 3 > len(data))
    return text


def check_printable(text: str, what: str = "diagram file", utf16: bool = False) -> None:
    """SourceFileError at the first character YAML does not allow (NUL, ESC, ...); utf16: the bytes
    looked like UTF-16 (every other one 0)."""
    m = NOT_PRINTABLE_RE.search(text)
    if m is not None:
        line, col = _line_col(text, m.start())
        code = ord(m.group())
        name = CONTROL_NAMES.get(code, "a control character")
        utf16 = utf16 and code == 0
        raise SourceFileError(f"the character U+{code:04X} ({name}) is not allowed in a {what}",
                              line=line, col=col,
                              why="the file looks like UTF-16 text (every other byte is 0)" if utf16 else
                                  "YAML files hold printable text, tabs and line breaks only",
                              fix="save the file as UTF-8" if utf16 else "remove it (a binary file, or text pasted "
                                                                          "from a terminal?)")


def _not_utf8(data: bytes, at: int, what: str) -> SourceFileError:
    start = data.rfind(b"\n", 0, at) + 1
    line = data.count(b"\n", 0, start) + 1
    col = len(data[start:at].decode("utf-8", "replace")) + 1
    byte = data[at]
    latin = bytes([byte]).decode("cp1252", "replace")
    hint = f" ('{latin}' in Latin-1 or Windows-1252: the file was probably saved in one of them)" \
        if latin.isprintable() and byte >= 0x80 else ""
    return SourceFileError(f"the byte 0x{byte:02X} is not UTF-8 text", line=line, col=col,
                           why=f"gflow reads a {what} as UTF-8 text" + hint,
                           fix="save the file as UTF-8 (e.g. iconv -f WINDOWS-1252 -t UTF-8 FILE)")


def _line_col(text: str, index: int) -> tuple[int, int]:
    start = text.rfind("\n", 0, index) + 1
    return text.count("\n", 0, start) + 1, index - start + 1


def read_text(path: str, limit: int = MAX_FILE_BYTES, what: str = "file") -> str:
    """read_bytes then decode_utf8; SourceFileError says what is wrong (FileNotFoundError passes)."""
    return decode_utf8(read_bytes(path, limit, what), what)


def quote(text: str, n: int = QUOTED_CHARS) -> str:
    """At most the first line of text, shortened to n characters: for messages that show a value."""
    first, _, rest = text.partition("\n")
    if len(first) > n:
        return first[:n] + "..."
    return first + ("..." if rest.strip() else "")
