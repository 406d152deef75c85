r"""Image headers: an image file's size read from its first bytes, without decoding it.

The room where a file's claimed width and height are read, so that
:func:`blindkit.data.io.decode_raw` can refuse a decompression bomb (a 1 MB PNG that decodes to
20000x20000 pixels) before OpenCV allocates anything. Formats read: PNG (``IHDR``), JPEG (the
first ``SOFn`` marker), BMP (core and info headers), TIFF (the first IFD, both byte orders;
not BigTIFF), WebP (``VP8``, ``VP8L`` and ``VP8X``), GIF, Sun raster and Netpbm (P1-P6, PFM).
Nothing here decodes pixels or allocates more than the header. :func:`image_format` names the
format of a file's first bytes, for every format OpenCV decodes.

:func:`read_header` returns ``None`` for a format it does not know (OpenCV's own limit then
applies) and raises :class:`HeaderError` for a file whose signature names a known format but
whose header is cut short or impossible (a zero width, an IFD past the end).

Example:
    >>> import struct
    >>> ihdr = struct.pack(">IIBBBBB", 640, 480, 8, 6, 0, 0, 0)
    >>> png = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr
    >>> read_header(png)
    ImageHeader(format='png', width=640, height=480, channels=4, bit_depth=8)
    >>> read_header(b"#?RADIANCE\n...") is None, image_format(b"#?RADIANCE\n...")
    (True, 'hdr')
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from dataclasses import dataclass

from blindkit.errors import BlindkitError

__all__ = ["HeaderError", "ImageHeader", "image_format", "read_header"]


class HeaderError(BlindkitError, ValueError):
    """A known format's header is cut short or impossible.

    Internal: :func:`blindkit.data.io.decode_raw` turns it into a line naming the file.
    """


@dataclass(frozen=True)
class ImageHeader:
    """What a header claims.

    Attributes:
        format: ``png``, ``jpeg``, ``bmp``, ``tiff`` or ``webp``.
        width: pixels per row.
        height: rows.
        channels: samples per pixel, where the header says so cheaply (else ``None``).
        bit_depth: bits per sample (BMP: per pixel), where cheap (else ``None``).
    """

    format: str
    width: int
    height: int
    channels: int | None = None
    bit_depth: int | None = None

    @property
    def pixels(self) -> int:
        """``width * height``."""
        return self.width * self.height


def _unpack(fmt: str, data: bytes, at: int) -> tuple[int, ...]:
    """``struct.unpack_from`` that raises :class:`HeaderError` past the end of ``data``."""
    if at < 0 or at + struct.calcsize(fmt) > len(data):
        raise HeaderError("header cut short")
    return struct.unpack_from(fmt, data, at)


def _sized(header: ImageHeader) -> ImageHeader:
    if header.width <= 0 or header.height <= 0:
        raise HeaderError(f"header claims {header.width}x{header.height} pixels")
    return header


_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


def _png(data: bytes) -> ImageHeader:
    length, kind = _unpack(">I4s", data, 8)
    if kind != b"IHDR" or length < 13:
        raise HeaderError("PNG without IHDR")
    width, height, depth, colour = _unpack(">IIBB", data, 16)
    return _sized(ImageHeader("png", width, height, _PNG_CHANNELS.get(colour), depth))


#: SOFn markers (frame headers): all of C0-CF except DHT (C4), JPG (C8) and DAC (CC).
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
#: Markers that stand alone (no length field): TEM, RST0-7, SOI.
_BARE = frozenset([0x01, *range(0xD0, 0xD9)])
_NOT_FF = re.compile(rb"[^\xff]")
#: A real JPEG has a few dozen segments before its frame header; a hostile one is cut off.
_MAX_SEGMENTS = 4096


def _jpeg(data: bytes) -> ImageHeader:
    at = 2
    for _ in range(_MAX_SEGMENTS):
        at = data.find(b"\xff", at)  # stray bytes before a marker: skipped, as libjpeg does
        found = _NOT_FF.search(data, at) if at >= 0 else None  # after the fill bytes
        if found is None:
            raise HeaderError("JPEG without a frame header")
        marker, at = data[found.start()], found.start() + 1
        if marker in _BARE:
            continue
        if marker == 0xD9:  # EOI before any frame
            raise HeaderError("JPEG without a frame header")
        (length,) = _unpack(">H", data, at)
        if marker in _SOF:
            depth, height, width, comps = _unpack(">BHHB", data, at + 2)
            return _sized(ImageHeader("jpeg", width, height, comps, depth))
        if length < 2:
            raise HeaderError("JPEG segment of length < 2")
        at += length
    raise HeaderError(f"JPEG with over {_MAX_SEGMENTS} segments before its frame header")


def _bmp(data: bytes) -> ImageHeader:
    (size,) = _unpack("<I", data, 14)
    if size == 12:  # BITMAPCOREHEADER
        width, height, _, bpp = _unpack("<HHHH", data, 18)
    elif size >= 40:
        width, height, _, bpp = _unpack("<iiHH", data, 18)
    else:
        raise HeaderError(f"BMP header of {size} bytes")
    return _sized(ImageHeader("bmp", width, abs(height), None, bpp))


_TIFF_TYPES = {3: "H", 4: "I"}  # SHORT, LONG


def _tiff(data: bytes) -> ImageHeader:
    order = "<" if data[:2] == b"II" else ">"
    (ifd,) = _unpack(order + "I", data, 4)
    (count,) = _unpack(order + "H", data, ifd)
    tags: dict[int, int] = {}
    depth_count = 0
    for k in range(count):
        tag, kind, n = _unpack(order + "HHI", data, ifd + 2 + 12 * k)
        code = _TIFF_TYPES.get(kind)
        if code is None or tag not in (256, 257, 258, 277):
            continue
        value_at = ifd + 2 + 12 * k + 8
        if n * struct.calcsize(code) > 4:  # the values live elsewhere: read the first
            (value_at,) = _unpack(order + "I", data, value_at)
        (tags[tag],) = _unpack(order + code, data, value_at)
        if tag == 258:
            depth_count = n
    if 256 not in tags or 257 not in tags:
        raise HeaderError("TIFF IFD without ImageWidth and ImageLength")
    channels = tags.get(277, depth_count or None)
    return _sized(ImageHeader("tiff", tags[256], tags[257], channels, tags.get(258)))


def _webp(data: bytes) -> ImageHeader:
    (kind,) = _unpack("4s", data, 12)
    if kind == b"VP8 ":
        (start,) = _unpack("3s", data, 23)
        if start != b"\x9d\x01\x2a":
            raise HeaderError("VP8 frame without its start code")
        width, height = _unpack("<HH", data, 26)
        return _sized(ImageHeader("webp", width & 0x3FFF, height & 0x3FFF, 3, 8))
    if kind == b"VP8L":
        sig, bits = _unpack("<BI", data, 20)
        if sig != 0x2F:
            raise HeaderError("VP8L stream without its signature")
        width, height = (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
        return ImageHeader("webp", width, height, 4 if bits >> 28 & 1 else 3, 8)
    if kind == b"VP8X":
        flags, w0, w1, w2, h0, h1, h2 = _unpack("<B3xBBBBBB", data, 20)
        width = (w0 | w1 << 8 | w2 << 16) + 1
        height = (h0 | h1 << 8 | h2 << 16) + 1
        return ImageHeader("webp", width, height, 4 if flags & 0x10 else 3, 8)
    raise HeaderError(f"WebP chunk {kind!r} is not VP8, VP8L or VP8X")


def _gif(data: bytes) -> ImageHeader:
    width, height = _unpack("<HH", data, 6)
    return _sized(ImageHeader("gif", width, height, None, 8))


def _sun(data: bytes) -> ImageHeader:
    width, height, depth = _unpack(">III", data, 4)
    return _sized(ImageHeader("sunras", width, height, None, depth))


def _pnm(data: bytes) -> ImageHeader:
    """Netpbm P1-P6 and PFM: ASCII ``magic width height [maxval]``, ``#`` comments."""
    tokens: list[bytes] = []
    for line in data[:1024].split(b"\n"):
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 3:
            break
    if len(tokens) < 3 or not (tokens[1].isdigit() and tokens[2].isdigit()):
        raise HeaderError("Netpbm header cut short")
    channels = 3 if tokens[0] in (b"P3", b"P6", b"PF") else 1
    return _sized(ImageHeader("pnm", int(tokens[1]), int(tokens[2]), channels))


_FORMATS: tuple[tuple[str, Callable[[bytes], bool], Callable[[bytes], ImageHeader]], ...] = (
    ("png", lambda d: d[:8] == b"\x89PNG\r\n\x1a\n", _png),
    ("jpeg", lambda d: d[:2] == b"\xff\xd8", _jpeg),
    ("bmp", lambda d: d[:2] == b"BM", _bmp),
    ("tiff", lambda d: d[:4] in (b"II*\x00", b"MM\x00*"), _tiff),
    ("webp", lambda d: d[:4] == b"RIFF" and d[8:12] == b"WEBP", _webp),
    ("gif", lambda d: d[:6] in (b"GIF87a", b"GIF89a"), _gif),
    ("sunras", lambda d: d[:4] == b"\x59\xa6\x6a\x95", _sun),
    ("pnm", lambda d: d[:2] in (b"P1", b"P2", b"P3", b"P4", b"P5", b"P6", b"PF", b"Pf"), _pnm),
)

#: Signatures of formats OpenCV decodes whose size is not read here (its own limit applies).
_OTHER_SIGNATURES: tuple[tuple[int, bytes, str], ...] = (
    (0, b"P7", "pam"),
    (0, b"#?RADIANCE", "hdr"),
    (0, b"#?RGBE", "hdr"),
    (0, b"\x76\x2f\x31\x01", "exr"),
    (0, b"\x00\x00\x00\x0cjP  \r\n\x87\n", "jpeg2000"),
    (0, b"\xff\x4f\xff\x51", "jpeg2000"),
    (4, b"ftypavif", "avif"),
    (4, b"ftypavis", "avif"),
)


def image_format(data: bytes) -> str | None:
    """The image format whose signature ``data`` (a file's first 32 bytes) starts with, if any.

    Covers the formats OpenCV decodes; a file without one of these signatures is not an image
    OpenCV reads (this replaces ``cv2.haveImageReader``, which takes a path).
    """
    for name, matches, _ in _FORMATS:
        if matches(data):
            return name
    for at, sig, name in _OTHER_SIGNATURES:
        if data[at : at + len(sig)] == sig:
            return name
    return None


def read_header(data: bytes) -> ImageHeader | None:
    """The size an image file's header claims, or ``None`` for a format not read here.

    Args:
        data: the file's bytes (the whole file, or at least its header; a TIFF's first IFD
            may lie anywhere).

    Raises:
        HeaderError: the signature names a known format but its header is cut short or
            impossible.
    """
    for _, matches, parse in _FORMATS:
        if matches(data):
            return parse(data)
    return None
