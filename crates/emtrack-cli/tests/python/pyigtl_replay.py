#!/usr/bin/env python3
"""`emtrack serve --replay` against a real third-party OpenIGTLink decoder: pyigtl (PyPI).

Usage: pyigtl_replay.py PATH/TO/emtrack

A PLUS-style sequence file (.igs.mha, written here, not by emtrack) of three tools
with irregular frame times and some INVALID frames is replayed; every TRANSFORM is
decoded by pyigtl's own message classes. The transforms must be the recorded ones
(float32), each frame's status its recorded status (header version 2
TransformStatus: OK, or MISSING for PLUS's INVALID), and the relative timing the recorded one: header timestamps within
1 ms, arrival times within 25 ms (a loaded machine's scheduling).

Prints "N passed, M failed" and exits 0 only if every test passed.
"""

import importlib.metadata
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback

import numpy as np
import pyigtl

TIMEOUT_S = 20.0
TOOLS = ["StylusToTracker", "ReferenceToTracker", "StylusToReference"]
FRAMES = 80


def rotation(axis, angle):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def recording():
    """(times, {tool: [4x4 per frame]}, {tool: [status per frame]})."""
    times, matrices, statuses = [], {t: [] for t in TOOLS}, {t: [] for t in TOOLS}
    t = 100.0
    for k in range(FRAMES):
        times.append(t)
        t += 0.02 + 0.008 * math.sin(0.7 * k)  # 12..28 ms, irregular
        for j, tool in enumerate(TOOLS):
            m = np.eye(4)
            m[:3, :3] = rotation([1, 0.3 * j, 0.2 + k * 0.01], 0.05 * k + j)
            m[:3, 3] = [100.0 * (j + 1) + k, -50.0 + 0.5 * k * j, 25.0 * math.cos(k / 9.0)]
            matrices[tool].append(m)
            statuses[tool].append("INVALID" if (k + j) % 7 == 3 else "OK")
    return times, matrices, statuses


def write_sequence(path, times, matrices, statuses):
    lines = [
        "ObjectType = Image", "NDims = 3", "AnatomicalOrientation = RAI", "BinaryData = True",
        "BinaryDataByteOrderMSB = False", "CenterOfRotation = 0 0 0", "CompressedData = False",
        "DimSize = 0 0 %d              " % len(times), "Kinds = domain domain list",
        "ElementSpacing = 1 1 1", "ElementType = MET_OTHER", "Offset = 0 0 0",
        "TransformMatrix = 1 0 0 0 1 0 0 0 1",
    ]
    for k, t in enumerate(times):
        lines.append("Seq_Frame%04d_FrameNumber = %d" % (k, 1000 + k))
        for tool in TOOLS:
            numbers = " ".join("%.17g" % v for v in matrices[tool][k].flatten())
            lines.append("Seq_Frame%04d_%sTransform = %s" % (k, tool, numbers))
            lines.append("Seq_Frame%04d_%sTransformStatus = %s" % (k, tool, statuses[tool][k]))
        lines.append("Seq_Frame%04d_Timestamp = %.6f" % (k, t))
        lines.append("Seq_Frame%04d_UnfilteredTimestamp = %.6f" % (k, t))
        lines.append("Seq_Frame%04d_ImageStatus = INVALID" % k)
    lines.append("ElementDataFile = LOCAL")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def read_exact(sock, n):
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            return None
        data += chunk
    return data


def receive_all(sock):
    """Every message until the server closes, decoded by pyigtl, with arrival times."""
    out = []
    while True:
        header = read_exact(sock, pyigtl.MessageBase.IGTL_HEADER_SIZE)
        if header is None:
            return out
        arrived = time.monotonic()
        fields = pyigtl.MessageBase.parse_header(header)
        body = read_exact(sock, fields["body_size"])
        assert body is not None, "stream ended inside a message"
        message = pyigtl.MessageBase.create_message(fields["message_type"])
        message.unpack(fields, body)
        out.append((arrived, message))


def start(emtrack, args):
    proc = subprocess.Popen([emtrack, "serve", "--listen", "127.0.0.1:0", *args],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    lines, ready, port = [], threading.Event(), []

    def pump():
        for line in proc.stderr:
            lines.append(line.rstrip("\n"))
            m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
            if m:
                port.append(int(m.group(1)))
                ready.set()
        ready.set()

    threading.Thread(target=pump, daemon=True).start()
    if not ready.wait(TIMEOUT_S) or not port:
        proc.kill()
        raise AssertionError("server did not start: " + "\n".join(lines))
    return proc, port[0], lines


def test_replay_reproduces_transforms_statuses_and_timing(emtrack, directory):
    times, matrices, statuses = recording()
    path = os.path.join(directory, "three_tools.igs.mha")
    write_sequence(path, times, matrices, statuses)
    proc, port, lines = start(emtrack, ["--replay", path, "--wait-clients", "1",
                                        "--igtl-version", "2"])
    try:
        sock = socket.create_connection(("127.0.0.1", port), timeout=TIMEOUT_S)
        messages = receive_all(sock)
        sock.close()
        assert proc.wait(TIMEOUT_S) == 0, "\n".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(messages) == FRAMES * len(TOOLS), len(messages)
    stamps, arrivals = [], []
    for k in range(FRAMES):
        frame = messages[k * len(TOOLS):(k + 1) * len(TOOLS)]
        for (arrived, m), tool in zip(frame, TOOLS):
            assert m.message_type == "TRANSFORM", m.message_type
            assert m.device_name == tool, (k, m.device_name)
            # PLUS's INVALID goes out as emtrack's MISSING (docs/reference.md §4.14).
            expected = "OK" if statuses[tool][k] == "OK" else "MISSING"
            assert m.metadata.get("TransformStatus") == expected, (k, tool, m.metadata)
            # float32 on the wire.
            diff = np.abs(np.asarray(m.matrix) - matrices[tool][k]).max()
            assert diff < 1e-4 * max(1.0, np.abs(matrices[tool][k]).max()), (k, tool, diff)
        stamps.append(frame[0][1].timestamp)
        assert all(f[1].timestamp == stamps[-1] for f in frame), "one timestamp per frame"
        arrivals.append(frame[0][0])
    worst_stamp = worst_arrival = 0.0
    for k in range(1, FRAMES):
        recorded = times[k] - times[0]
        stamped = stamps[k] - stamps[0]
        assert abs(stamped - recorded) < 1e-3, (k, stamped, recorded)
        arrived = arrivals[k] - arrivals[0]
        assert abs(arrived - recorded) < 0.025, (k, arrived, recorded)
        worst_stamp = max(worst_stamp, abs(stamped - recorded))
        worst_arrival = max(worst_arrival, abs(arrived - recorded))
    print("     relative timing over %d frames: header timestamps within %.1f us, "
          "arrivals within %.2f ms" % (FRAMES, worst_stamp * 1e6, worst_arrival * 1e3))
    assert any("stopped:" in line for line in lines), lines


def main():
    import harness
    return harness.run(__doc__, [test_replay_reproduces_transforms_statuses_and_timing], " replay")


if __name__ == "__main__":
    sys.exit(main())
