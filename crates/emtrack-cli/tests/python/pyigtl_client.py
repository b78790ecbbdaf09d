#!/usr/bin/env python3
"""`emtrack serve` against a real third-party OpenIGTLink client: pyigtl (PyPI).

Usage: pyigtl_client.py PATH/TO/emtrack

The expected transform is computed here, independently of emtrack, from the pose
(R, alpha, beta, psi, theta, phi) with the conventions of docs/reference.md §1:
p = R (sin b cos a, sin b sin a, cos b), P = Rx(phi) Ry(theta) Rz(psi) written as the
paper's matrix, S = -G o (P M) / R^3 with M = I - 3 u u^T and the paper's Table 1 gains.
The OpenIGTLink TRANSFORM must carry [P^T | 1000 p] (millimetres).

Prints "N passed, M failed" and exits 0 only if every test passed.
"""

import importlib.metadata
import math
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback

import crcmod
import numpy as np
import pyigtl

# The paper's Table 1, G[r][t]: rows receiver x, y, z; columns transmitter x, y, z.
GAINS = np.array([
    [299.76, 356.78, 400.54],
    [308.91, 367.66, 412.76],
    [316.12, 376.25, 422.40],
])

# Table 2, station 1: R m, alpha, beta, psi, theta, phi in degrees.
POSE = (0.30, 30.0, 45.0, 10.0, 30.0, 45.0)

# CRC-64/ECMA-182 as third-party code computes it (the same as pyigtl's).
CRC64 = crcmod.mkCrcFun(0x142F0E1EBA9EA3693, rev=False, initCrc=0, xorOut=0)

TIMEOUT_S = 20.0


def pose_matrices(r_m, alpha_deg, beta_deg, psi_deg, theta_deg, phi_deg):
    a, b = math.radians(alpha_deg), math.radians(beta_deg)
    psi, th, ph = (math.radians(x) for x in (psi_deg, theta_deg, phi_deg))
    u = np.array([math.sin(b) * math.cos(a), math.sin(b) * math.sin(a), math.cos(b)])
    sp, cp = math.sin(psi), math.cos(psi)
    st, ct = math.sin(th), math.cos(th)
    sr, cr = math.sin(ph), math.cos(ph)
    p_matrix = np.array([
        [cp * ct, sp * ct, -st],
        [cp * st * sr - sp * cr, sp * st * sr + cp * cr, sr * ct],
        [cp * st * cr + sp * sr, sp * st * cr - cp * sr, ct * cr],
    ])
    return r_m * u, u, p_matrix


def signal_matrix(r_m, u, p_matrix):
    m = np.eye(3) - 3.0 * np.outer(u, u)
    return -GAINS * (p_matrix @ m) / r_m ** 3


def expected_transform():
    position_m, u, p_matrix = pose_matrices(*POSE)
    t = np.eye(4)
    t[:3, :3] = p_matrix.T
    t[:3, 3] = 1000.0 * position_m
    return t, p_matrix, signal_matrix(POSE[0], u, p_matrix)


class Server:
    """`emtrack serve` on an ephemeral loopback port; stderr collected."""

    def __init__(self, emtrack, extra_args):
        self.proc = subprocess.Popen(
            [emtrack, "serve", "--listen", "127.0.0.1:0", *extra_args],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        self.lines = []
        self.port = None
        ready = threading.Event()

        def pump():
            for line in self.proc.stderr:
                self.lines.append(line.rstrip("\n"))
                m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
                if m:
                    self.port = int(m.group(1))
                    ready.set()
            ready.set()

        self.thread = threading.Thread(target=pump, daemon=True)
        self.thread.start()
        if not ready.wait(TIMEOUT_S) or self.port is None:
            self.stop()
            raise AssertionError("server did not start: " + "\n".join(self.lines))

    def interrupt(self):
        """SIGINT, as Ctrl-C; returns the exit status."""
        self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(TIMEOUT_S)
        finally:
            self.thread.join(5)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def write_one_matrix_file(directory, s):
    path = os.path.join(directory, "one.txt")
    with open(path, "w") as f:
        f.write("# one signal matrix, row-major (station 1 of the paper's Table 2)\n")
        f.write(" ".join("%.17g" % v for v in s.flatten()) + "\n")
    return path


def check_transform(matrix, expected, p_matrix):
    matrix = np.asarray(matrix, dtype=float)
    assert matrix.shape == (4, 4), matrix.shape
    # float32 on the wire: 1e-6 on the rotation, 1e-4 mm on ~200 mm.
    assert np.allclose(matrix[:3, :3], expected[:3, :3], atol=1e-6, rtol=0), matrix
    assert np.allclose(matrix[:3, 3], expected[:3, 3], atol=1e-4, rtol=0), matrix
    assert np.array_equal(matrix[3], [0, 0, 0, 1]), matrix
    # The attitude P^T, not P itself (P is not symmetric for this pose).
    assert not np.allclose(matrix[:3, :3], p_matrix, atol=1e-3)


def pyigtl_receive(port, device="SensorToTracker"):
    # pyigtl's receive loop polls with a 10 ms socket timeout and only looks at stop()
    # between bursts: the servers here stream at 20 Hz so that stop() returns promptly.
    client = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=port)
    try:
        message = client.wait_for_message(device, timeout=TIMEOUT_S)
    finally:
        client.stop()
    assert message is not None, "pyigtl received no %s message" % device
    return message


def test_pyigtl_receives_exact_pose(emtrack, directory):
    expected, p_matrix, s = expected_transform()
    path = write_one_matrix_file(directory, s)
    server = Server(emtrack, ["--input", path, "--loop", "--rate-hz", "20",
                              "--count", "2000", "--wait-clients", "1"])
    try:
        message = pyigtl_receive(server.port)
        assert message.message_type == "TRANSFORM", message.message_type
        assert message.device_name == "SensorToTracker", message.device_name
        assert message.header_version == 1, message.header_version
        check_transform(message.matrix, expected, p_matrix)
        # Timestamp: the frame time on the Unix clock.
        assert abs(message.timestamp - time.time()) < 60, message.timestamp
        status = server.interrupt()
        assert status == 0, "exit status %s after SIGINT" % status
        assert any("connected" in line for line in server.lines), server.lines
        assert any("stopped:" in line for line in server.lines), server.lines
    finally:
        server.stop()


def test_header_version_2_metadata(emtrack, directory):
    expected, p_matrix, s = expected_transform()
    path = write_one_matrix_file(directory, s)
    server = Server(emtrack, ["--input", path, "--loop", "--rate-hz", "20",
                              "--count", "2000", "--wait-clients", "1",
                              "--igtl-version", "2", "--device", "Probe"])
    try:
        message = pyigtl_receive(server.port, "Probe")
        assert message.header_version == 2, message.header_version
        assert message.metadata.get("TransformStatus") == "OK", message.metadata
        check_transform(message.matrix, expected, p_matrix)
        assert server.interrupt() == 0
    finally:
        server.stop()


def read_exact(sock, n):
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise AssertionError("connection closed after %d of %d bytes" % (len(data), n))
        data += chunk
    return data


def read_message(sock):
    header = read_exact(sock, 58)
    version, type_name, device, ts, body_size, crc = struct.unpack("> H 12s 20s Q Q Q", header)
    body = read_exact(sock, body_size)
    assert CRC64(body) == crc, "CRC mismatch"
    return (version, type_name.rstrip(b"\0").decode(), device.rstrip(b"\0").decode(),
            ts, body)


def pack_message(type_name, device, body=b""):
    return struct.pack("> H 12s 20s Q Q Q", 1, type_name.encode(), device.encode(), 0,
                       len(body), CRC64(body)) + body


def test_raw_socket_crc_and_status_query(emtrack, directory):
    """Hundreds of TRANSFORMs with valid CRCs (crcmod), and GET_STATUS answered."""
    expected, p_matrix, s = expected_transform()
    path = write_one_matrix_file(directory, s)
    server = Server(emtrack, ["--input", path, "--loop", "--rate-hz", "1000",
                              "--count", "300", "--wait-clients", "1"])
    try:
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=TIMEOUT_S)
        sock.sendall(pack_message("GET_STATUS", ""))
        transforms = 0
        statuses = []
        while True:
            try:
                version, type_name, device, ts, body = read_message(sock)
            except AssertionError as e:
                if "closed after 0 of 58" in str(e):
                    break
                raise
            assert version == 1
            if type_name == "TRANSFORM":
                assert device == "SensorToTracker"
                assert len(body) == 48
                values = struct.unpack("> 12f", body)
                m = np.eye(4)
                m[:3, :3] = np.array(values[:9]).reshape(3, 3).T  # columns first
                m[:3, 3] = values[9:]
                check_transform(m, expected, p_matrix)
                transforms += 1
            elif type_name == "STATUS":
                code, = struct.unpack("> H", body[:2])
                statuses.append(code)
        sock.close()
        assert transforms == 300, transforms
        # 1: OK, or 13: not ready if the query came before the first pose.
        assert len(statuses) == 1 and statuses[0] in (1, 13), statuses
        assert server.proc.wait(TIMEOUT_S) == 0
    finally:
        server.stop()


def main():
    import harness
    return harness.run(__doc__, [test_pyigtl_receives_exact_pose, test_header_version_2_metadata,
             test_raw_socket_crc_and_status_query], "")


if __name__ == "__main__":
    sys.exit(main())
