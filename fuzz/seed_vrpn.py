"""Cut the VRPN seeds of ``fuzz/corpus/vrpn_wire/`` from packet captures (classic pcap,
Ethernet or Linux cooked, IPv4, TCP or UDP): each TCP direction's bytes after the 24-byte cookie
become one seed (its message stream), each UDP datagram another, the cookie a third kind.

    python3 fuzz/seed_vrpn.py ../shared/vrpn/*.pcap
"""

from __future__ import annotations

import hashlib
import os
import struct
import sys


def packets(path: str):
    with open(path, "rb") as f:
        data = f.read()
    magic = struct.unpack("<I", data[:4])[0]
    endian = "<" if magic in (0xA1B2C3D4, 0xA1B23C4D) else ">"
    linktype = struct.unpack(endian + "I", data[20:24])[0]
    off = 24
    while off + 16 <= len(data):
        _, _, incl, _ = struct.unpack(endian + "IIII", data[off:off + 16])
        frame = data[off + 16:off + 16 + incl]
        off += 16 + incl
        if linktype == 1:
            ip = frame[14:]
        elif linktype == 113:
            ip = frame[16:]
        elif linktype == 0:
            ip = frame[4:]
        else:
            ip = frame
        if len(ip) < 20 or ip[0] >> 4 != 4:
            continue
        ihl = (ip[0] & 15) * 4
        proto = ip[9]
        seg = ip[ihl:]
        if proto == 6 and len(seg) >= 20:
            sport, dport = struct.unpack(">HH", seg[:4])
            doff = (seg[12] >> 4) * 4
            yield "tcp", (sport, dport), seg[doff:]
        elif proto == 17 and len(seg) >= 8:
            sport, dport = struct.unpack(">HH", seg[:4])
            yield "udp", (sport, dport), seg[8:]


def main() -> int:
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus", "vrpn_wire")
    os.makedirs(out, exist_ok=True)
    seeds: list[bytes] = []
    for path in sys.argv[1:]:
        streams: dict[tuple[int, int], bytes] = {}
        for proto, ports, payload in packets(path):
            if not payload:
                continue
            if proto == "udp":
                seeds.append(payload)
            else:
                streams[ports] = streams.get(ports, b"") + payload
        for data in streams.values():
            if data.startswith(b"vrpn: ver."):
                seeds.append(data[:24])
                data = data[24:]
            if data:
                seeds.append(data[:16384])
    for s in seeds:
        name = hashlib.sha1(s).hexdigest()[:16] + ".bin"
        with open(os.path.join(out, name), "wb") as f:
            f.write(s)
    print(f"{len(set(seeds))} seeds in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
