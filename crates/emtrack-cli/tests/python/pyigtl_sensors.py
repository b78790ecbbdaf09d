#!/usr/bin/env python3
"""Issue 14's acceptance: four sensors (12 channels) at 166.7 frames/s through
`emtrack serve --tracker-config`, received and decoded by pyigtl (PyPI).

Usage: pyigtl_sensors.py PATH/TO/emtrack

The capture is synthesized here with numpy, independently of emtrack: in slot t of
each frame, receiver axis r of sensor k (channel 3k + r) carries
S_k[r][t] cos(2 pi F n / fs) plus white noise, S_k = -G o (P M) / R^3 from the pose
(docs/reference.md §1, the conventions of pyigtl_client.py). Three tools with a tip
(Stylus, Needle, Probe) and a reference sensor (Ref); the expected transforms are
composed here: XToTracker = [P^T | 1000 p], XToRef = inv(RefToTracker) XToTracker,
XTipToRef = XToRef [I | tip].

Events: the Probe's channels go silent for frames 200-299 (MISSING from the first
silent frame), the Needle leaves its calibrated workspace for frames 350-449
(OUT_OF_VOLUME, pose kept). Every frame's ten TRANSFORMs must arrive with the frame's
timestamp (1/166.67 s apart), each with header v2's TransformStatus, and one STATUS
message per sensor at the first frame and at every change.

pyigtl keeps only the latest message per device, so the socket is read here and each
message is decoded with pyigtl's own MessageBase (header, extended header, metadata,
TRANSFORM body); pyigtl has no STATUS class, so that body is unpacked by hand.

Prints "N passed, M failed" and exits 0 only if every test passed.
"""

import importlib.metadata
import os
import socket
import struct
import sys
import tempfile
import time
import traceback

import numpy as np
import pyigtl

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pyigtl_client import CRC64, TIMEOUT_S, Server, pose_matrices, read_exact, signal_matrix  # noqa: E402

FS_HZ = 100_000.0
CARRIER_HZ = 10_000.0
SLOT = 200
FRAME = 3 * SLOT
FRAMES = 500
NOISE_RMS = 5.0
TIP_M = np.array([0.0, 0.0, 0.12])

# name, channels, pose (R m, alpha, beta, psi, theta, phi in degrees), has a tip
SENSORS = [
    ("Stylus", (0.25, 20.0, 80.0, 30.0, -20.0, 60.0), True),
    ("Needle", (0.30, -25.0, 100.0, -40.0, 10.0, -80.0), True),
    ("Ref", (0.35, 5.0, 95.0, 10.0, 5.0, 170.0), False),
    ("Probe", (0.28, 40.0, 70.0, 70.0, 30.0, 20.0), True),
]
SILENT = range(200, 300)     # Probe
OUTSIDE = range(350, 450)    # Needle, moved by NEEDLE_SHIFT_M
NEEDLE_SHIFT_M = np.array([0.0, 0.0, 0.08])


def sensor_pose(k, frame):
    """(position_m, P) of sensor k in a frame."""
    position_m, _, p_matrix = pose_matrices(*SENSORS[k][1])
    if k == 1 and frame in OUTSIDE:
        position_m = position_m + NEEDLE_SHIFT_M
    return position_m, p_matrix


def signal(k, frame):
    if k == 3 and frame in SILENT:
        return np.zeros((3, 3))
    position_m, p_matrix = sensor_pose(k, frame)
    r_m = np.linalg.norm(position_m)
    return signal_matrix(r_m, position_m / r_m, p_matrix)


def write_capture(path):
    rng = np.random.default_rng(14)
    n = np.arange(FRAME)
    # The carrier at absolute sample index (a frame holds whole cycles).
    carrier = np.cos(2 * np.pi * CARRIER_HZ / FS_HZ * n)
    with open(path, "wb") as f:
        for frame in range(FRAMES):
            block = np.zeros((FRAME, 12))
            for k in range(4):
                s = signal(k, frame)
                for t in range(3):
                    rows = slice(t * SLOT, (t + 1) * SLOT)
                    for r in range(3):
                        block[rows, 3 * k + r] = s[r, t] * carrier[rows]
            block += NOISE_RMS * rng.standard_normal(block.shape)
            f.write(block.astype("<f4").tobytes())


def write_config(path):
    needle = sensor_pose(1, 0)[0]
    lo, hi = needle - 0.05, needle + 0.05
    with open(path, "w") as f:
        f.write('reference = "Ref"\n')
        for k, (name, _, tip) in enumerate(SENSORS):
            f.write('[[sensor]]\nname = "%s"\nchannels = [%d, %d, %d]\n'
                    % (name, 3 * k, 3 * k + 1, 3 * k + 2))
            if tip:
                f.write("tip_from_sensor_m = [%r, %r, %r]\n" % tuple(map(float, TIP_M)))
            if name == "Needle":
                f.write("[sensor.workspace]\nmin_m = [%r, %r, %r]\nmax_m = [%r, %r, %r]\n"
                        % tuple(map(float, (*lo, *hi))))


def to_tracker(k, frame):
    position_m, p_matrix = sensor_pose(k, frame)
    t = np.eye(4)
    t[:3, :3] = p_matrix.T
    t[:3, 3] = 1000.0 * position_m
    return t


def tip(t):
    m = np.eye(4)
    m[:3, 3] = 1000.0 * TIP_M
    return t @ m


def expected(frame):
    """{device: (4x4 matrix in mm or None, status)} of one frame, in sending order."""
    status = {}
    for k, (name, _, _) in enumerate(SENSORS):
        status[name] = "OK"
    if frame in SILENT:
        status["Probe"] = "MISSING"
    if frame in OUTSIDE:
        status["Needle"] = "OUT_OF_VOLUME"
    ref = to_tracker(2, frame)
    out = {}
    for k, (name, _, has_tip) in enumerate(SENSORS):
        own = None if status[name] == "MISSING" else to_tracker(k, frame)
        out[name + "ToTracker"] = (own, status[name])
        if name == "Ref":
            continue
        combined = status[name]
        rel = None if own is None else np.linalg.inv(ref) @ own
        out[name + "ToRef"] = (rel, combined)
        if has_tip:
            out[name + "TipToRef"] = (None if rel is None else tip(rel), combined)
    return out


def receive_all(port):
    """Every message until the server closes: (type, device, timestamp, message)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=TIMEOUT_S)
    got = []
    try:
        while True:
            try:
                header = read_exact(sock, pyigtl.MessageBase.IGTL_HEADER_SIZE)
            except AssertionError as e:
                if "closed after 0 of" in str(e):
                    return got
                raise
            fields = pyigtl.MessageBase.parse_header(header)
            body = read_exact(sock, fields["body_size"])
            crc, = struct.unpack("> Q", header[50:58])
            assert CRC64(body) == crc, "CRC mismatch"
            kind = fields["message_type"]
            if kind == "STATUS":
                # Extended header (12 bytes), then code, subcode, error name, message.
                ext, = struct.unpack("> H", body[:2])
                code, subcode, name = struct.unpack("> H q 20s", body[ext:ext + 30])
                got.append((kind, fields["device_name"], fields["timestamp"],
                            (code, name.rstrip(b"\0").decode(),
                             body[ext + 30:].split(b"\0")[0].decode())))
            else:
                message = pyigtl.MessageBase.create_message(kind)
                assert message is not None, kind
                message.unpack(fields, body)
                got.append((kind, message.device_name, message.timestamp, message))
    finally:
        sock.close()


def test_four_sensors_every_transform_of_every_frame_with_statuses(emtrack, directory):
    capture = os.path.join(directory, "four.f32")
    config = os.path.join(directory, "tracker.toml")
    write_capture(capture)
    write_config(config)
    server = Server(emtrack, ["--capture", capture, "--raw-f32", "--channels", "12",
                              "--tracker-config", config, "--igtl-version", "2",
                              "--wait-clients", "1"])
    try:
        t0 = time.time()
        got = receive_all(server.port)
        elapsed = time.time() - t0
        assert server.proc.wait(TIMEOUT_S) == 0, "\n".join(server.lines)
    finally:
        server.stop()
    transforms = [g for g in got if g[0] == "TRANSFORM"]
    statuses = [g for g in got if g[0] == "STATUS"]
    per_frame = len(expected(0))
    assert per_frame == 10, per_frame
    assert len(transforms) == FRAMES * per_frame, (len(transforms), FRAMES * per_frame)
    # Paced at the capture's own rate: 500 frames of 6 ms.
    assert 2.5 < elapsed < 10.0, elapsed
    dt = FRAME / FS_HZ
    stamps = []
    for frame in range(FRAMES):
        chunk = transforms[frame * per_frame:(frame + 1) * per_frame]
        want = expected(frame)
        assert [c[1] for c in chunk] == list(want), (frame, [c[1] for c in chunk])
        stamp = chunk[0][2]
        assert all(c[2] == stamp for c in chunk), frame
        stamps.append(stamp)
        for kind, device, _, message in chunk:
            matrix, status = want[device]
            assert message.header_version == 2
            got_status = message.metadata.get("TransformStatus")
            assert got_status == status, (frame, device, got_status, status)
            m = np.asarray(message.matrix, dtype=float)
            if matrix is None:
                assert np.array_equal(m, np.eye(4)), (frame, device, m)
            else:
                assert np.allclose(m[:3, :3], matrix[:3, :3], atol=2e-3), (frame, device, m)
                assert np.allclose(m[:3, 3], matrix[:3, 3], atol=0.5), (frame, device, m, matrix)
    steps = np.diff(stamps)
    # The frame's due time on the wall clock: strictly increasing, 6 ms apart on
    # average; a frame sent late (a loaded machine) is stamped at most one period
    # before it was sent, so single steps vary (docs/reference.md §5).
    assert steps.min() > 0, steps.min()
    span = stamps[-1] - stamps[0]
    assert 0.95 * (FRAMES - 1) * dt < span < 1.25 * (FRAMES - 1) * dt, span
    assert abs(stamps[0] - t0) < 5.0, (stamps[0], t0)
    # STATUS: every sensor at the first frame, then each change, with that frame's stamp.
    index = {s: k for k, s in enumerate(stamps)}
    seen = [(index.get(s[2]), s[1], s[3][0], s[3][1]) for s in statuses]
    want = [(0, "Stylus", 1, "OK"), (0, "Needle", 1, "OK"), (0, "Ref", 1, "OK"),
            (0, "Probe", 1, "OK"), (200, "Probe", 16, "MISSING"), (300, "Probe", 1, "OK"),
            (350, "Needle", 8, "OUT_OF_VOLUME"), (450, "Needle", 1, "OK")]
    assert seen == want, seen
    assert "no signal on receiver channel" in statuses[4][3][2], statuses[4]


def main():
    import harness
    return harness.run(__doc__, [test_four_sensors_every_transform_of_every_frame_with_statuses], ", sensors")


if __name__ == "__main__":
    sys.exit(main())
