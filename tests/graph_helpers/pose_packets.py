"""A passive observer of the poses that reach a host: it reads every frame on the host's eth0
(an AF_PACKET socket: it sends nothing, and takes no bandwidth from a throttled link, unlike a
second DDS reader, which doubles the pose traffic) and writes one JSON line per RTPS DATA
submessage of a user topic that came from the mocap host's address and carries a PoseStamped.

Usage: pose_packets.py OUT.jsonl SOURCE_IP [--iface eth0]
Every line: {"t": time.time() on arrival, "stamp": the pose's header stamp (s), "src"}.
Prints "ready" once it listens. Stops on SIGINT/SIGTERM.

Wire format read (RTPS 2.x, as Fast DDS sends a small sample): a UDP datagram with "RTPS", a
20-byte header, then submessages of [id u8, flags u8, length u16 (flags bit 0: little endian)];
DATA (0x15) holds extraFlags u16, octetsToInlineQos u16, readerId, writerId (entity kind in its
last byte: 0x02/0x03 for user writers, 0xc2/0xc3 builtin), writerSN u64, [inline QoS], then the
serialized payload: a 4-byte encapsulation header and the CDR PoseStamped, which starts with
header.stamp (sec i32, nanosec u32) and frame_id (u32 length incl. NUL, characters).
"""

from __future__ import annotations

import json
import select
import signal
import socket
import struct
import sys
import time

ETH_P_IP = 0x0800
DATA = 0x15
USER_WRITER_KINDS = (0x02, 0x03)


def poses_in(udp_payload: bytes, frame_id: bytes = b"world") -> list[float]:
    """Header stamps of the PoseStamped DATA submessages in one RTPS datagram."""
    if len(udp_payload) < 20 or udp_payload[:4] != b"RTPS":
        return []
    stamps, off = [], 20
    while off + 4 <= len(udp_payload):
        sub_id, flags = udp_payload[off], udp_payload[off + 1]
        endian = "<" if flags & 1 else ">"
        (length,) = struct.unpack_from(endian + "H", udp_payload, off + 2)
        body = udp_payload[off + 4: off + 4 + length] if length else udp_payload[off + 4:]
        if sub_id == DATA and len(body) >= 20 and body[11] in USER_WRITER_KINDS:
            (to_inline_qos,) = struct.unpack_from(endian + "H", body, 2)
            payload = body[4 + to_inline_qos:]
            if not flags & 0x02 and len(payload) >= 16:  # no inline QoS: the payload follows
                cdr = "<" if payload[1] == 1 else ">"  # encapsulation CDR_LE (0x0001) or CDR_BE
                sec, nsec, n = struct.unpack_from(cdr + "iII", payload, 4)
                if payload[16:16 + n].rstrip(b"\0") == frame_id:
                    stamps.append(sec + 1e-9 * nsec)
        if length == 0:
            break
        off += 4 + length
    return stamps


def main() -> int:
    args = sys.argv[1:]
    iface = "eth0"
    if "--iface" in args:
        k = args.index("--iface")
        iface = args[k + 1]
        del args[k:k + 2]
    out_path, source = args
    src = socket.inet_aton(source)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, _f: stop.append(s))
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(ETH_P_IP))
    sock.bind((iface, ETH_P_IP))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    print("ready", flush=True)
    with open(out_path, "a", buffering=1) as out:
        while not stop:
            if not select.select([sock], [], [], 0.1)[0]:
                continue
            packet, (_, _, pkttype, _, _) = sock.recvfrom(65535)
            t = time.time()
            if pkttype == socket.PACKET_OUTGOING or len(packet) < 28 or packet[9] != 17 or packet[12:16] != src:
                continue  # not a UDP datagram from the source
            ihl = 4 * (packet[0] & 0x0F)
            for stamp in poses_in(packet[ihl + 8:]):
                out.write(json.dumps({"t": t, "stamp": stamp, "src": source}) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
