"""Phones on the network: the machine's LAN address and the URL as a terminal QR code."""

from __future__ import annotations

import socket

import segno


def lan_address() -> str:
    """The IPv4 address this machine uses to reach its network (no packet is sent).

    Connecting a UDP socket only picks the route; 127.0.0.1 when there is none.
    """
    for probe in ("192.0.2.1", "10.255.255.255", "172.16.255.255"):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.connect((probe, 9))
            addr = s.getsockname()[0]
            if addr and not addr.startswith("127.") and addr != "0.0.0.0":
                return addr
        except OSError:
            pass
        finally:
            s.close()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            addr = info[4][0]
            if not addr.startswith("127."):
                return addr
    except OSError:
        pass
    return "127.0.0.1"


def print_qr(url: str, file=None) -> None:
    """Print the URL's QR code: ANSI colours on a terminal (right on dark and light themes), blocks otherwise."""
    import io
    import sys

    out = file or sys.stdout
    if hasattr(out, "isatty") and out.isatty():
        buf = io.StringIO()
        segno.make(url, error="m").terminal(out=buf, compact=True, border=2)
        out.write(buf.getvalue())
    else:
        out.write(qr_text(url) + "\n")
    out.flush()


def qr_text(url: str, compact: bool = True) -> str:
    """The URL as a QR code drawn with block characters, for a terminal."""
    qr = segno.make(url, error="m")
    rows = [[bool(v) for v in row] for row in qr.matrix_iter(scale=1, border=2)]
    if not compact:
        return "\n".join("".join("██" if v else "  " for v in row) for row in rows)
    # two QR rows per text line: upper and lower half blocks (dark modules drawn as ink)
    out = []
    for i in range(0, len(rows), 2):
        top, bot = rows[i], rows[i + 1] if i + 1 < len(rows) else [False] * len(rows[i])
        line = []
        for t, b in zip(top, bot):
            line.append("█" if t and b else "▀" if t else "▄" if b else " ")
        out.append("".join(line))
    return "\n".join(out)
