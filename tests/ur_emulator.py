"""A UR controller on the wire, for the real ur_rtde client: dashboard, script and RTDE ports.

Test support only (not a runtime dependency). ``UREmulator(host)`` serves, on a loopback
address of its own (127.x.y.z: the ports are fixed, so one address per emulator):

- the dashboard server (29999): the greeting, ``PolyscopeVersion``, ``get serial number``,
  ``is in remote control``, ``stop``, ``popup``, ``close popup``, anything else "ok";
- the script port (30003, and 30002): the control script ur_rtde uploads starts the
  emulated program (``runtime_state`` PLAYING, ``signal_ready``);
- RTDE (30004): protocol version 2, the controller version, output and input recipes,
  start and pause, data packages at each connection's frequency; the input packages
  carry ur_rtde's commands in input_int_register_0 and its doubles (its control script's
  register protocol, ``scripts/rtde_control.script`` of ur_rtde: 1 ready for a command,
  2 done with it; SERVOL 24 and SPEEDL 10 are real-time, SERVO_STOP 16, SPEED_STOP 15 and
  STOP_SCRIPT 255 are not).

The TCP follows the commands as a UR's does, roughly: servoL moves the pose toward the
target with a first-order lag of the lookahead time, speedL integrates the tool velocity
for its time, the stops hold the pose. Faults a test can set: ``protective_stop()``,
``emergency_stop()``, ``stop_program()``, ``drop_receive()`` (the receive interface's
RTDE connections closed, the control one kept), ``drop_all()``, ``freeze()`` (data
packages keep coming with the timestamp and pose frozen), ``zeros()`` (the pose reads
zeros), ``remote_control = False``. Variable types are RTDE's own (VECTOR6D, DOUBLE, INT32,
UINT32, UINT64, VECTOR6INT32, VECTOR3D); a variable it does not know is NOT_FOUND.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np

VECTOR3 = {"actual_tool_accelerometer", "payload_cog", "elbow_position", "elbow_velocity"}
INT32 = {"robot_mode", "safety_mode"}
UINT32 = {"runtime_state", "robot_status_bits", "safety_status_bits",
          "output_bit_registers0_to_31", "output_bit_registers32_to_63"}  # fmt: skip
UINT64 = {"actual_digital_input_bits", "actual_digital_output_bits"}
DOUBLE = {"timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction",
          "actual_momentum", "actual_main_voltage", "actual_robot_voltage",
          "actual_robot_current", "standard_analog_input0", "standard_analog_input1",
          "standard_analog_output0", "standard_analog_output1", "payload"}  # fmt: skip
VECTOR6 = {"target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q",
           "actual_qd", "actual_qdd", "actual_current", "actual_moment", "joint_control_output",
           "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose",
           "target_TCP_speed", "joint_temperatures", "actual_joint_voltage", "ft_raw_wrench",
           "payload_inertia"}  # fmt: skip
REALTIME = {9, 10, 11, 24, 6, 25, 26, 27, 38, 58}  # the script's real-time commands
PLAYING, STOPPED = 2, 1
SERVOL, SPEEDL, SPEED_STOP, SERVO_STOP, STOP_SCRIPT, SET_WATCHDOG = 24, 10, 15, 16, 255, 35
MOVEL = 3


def rtde_type(name: str) -> str:
    if name in VECTOR3:
        return "VECTOR3D"
    if name in VECTOR6:
        return "VECTOR6D"
    if name in DOUBLE or name.startswith(("output_double_register_", "input_double_register_")):
        return "DOUBLE"
    if name in INT32 or name.startswith(("output_int_register_", "input_int_register_")):
        return "INT32"
    if name in UINT32:
        return "UINT32"
    if name in UINT64:
        return "UINT64"
    if name == "joint_mode":
        return "VECTOR6INT32"
    if name == "external_force_torque":
        return "VECTOR6D"
    return "NOT_FOUND"


PACK = {"VECTOR3D": ">3d", "VECTOR6D": ">6d", "DOUBLE": ">d", "INT32": ">i", "UINT32": ">I",
        "UINT64": ">Q", "VECTOR6INT32": ">6i"}  # fmt: skip


def _recv_exact(conn, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            raise ConnectionError("closed")
        data += chunk
    return data


class UREmulator:
    """See the module docstring. `start_pose`: the TCP [x, y, z, rx, ry, rz] (base frame)."""

    def __init__(self, host: str = "127.0.0.1", start_pose=(0.3, -0.1, 0.2, 0.0, 3.14, 0.0),
                 version=(5, 11, 1, 0), rate_hz: float = 500.0,
                 protective_stop_after: int = 0):  # fmt: skip
        self.host, self.version, self.rate_hz = host, tuple(version), rate_hz
        self.protective_stop_after = protective_stop_after  # servoL commands, then a stop
        self.lock = threading.Lock()
        self.pose = np.array(start_pose, dtype=float)
        self.target = self.pose.copy()
        self.velocity = np.zeros(6)
        self.velocity_until = 0.0
        self.lookahead = 0.1
        self.mode = "idle"  # idle, servo, speed
        self.runtime_state = STOPPED
        self.script_state = 0  # output_int_register_0
        self.executing = False
        self.safety_bits = 1  # normal mode
        self.remote_control = True
        self.frozen = None  # (timestamp, pose) while frozen
        self.pose_zeros = False
        self.t0 = time.monotonic()
        self.commands = []  # (time, cmd, values) of every command package the client sent
        self.watchdog_s = 0.0  # set by setWatchdog: the longest gap between packages
        self.watchdog_fired = None  # when it stopped the program
        self.last_package = 0.0
        self.inputs = {}  # input register name -> value (the last package's)
        self.rtde_connections = []  # (socket, kind): kind "control" (it sends inputs) or "receive"
        self.scripts = []  # the scripts uploaded
        self._stop = threading.Event()
        self._servers = []
        for port, handler in ((29999, self._dashboard), (30003, self._script),
                              (30002, self._script), (30004, self._rtde)):  # fmt: skip
            server = socket.create_server((host, port), reuse_port=False)
            server.settimeout(0.2)
            self._servers.append(server)
            threading.Thread(target=self._accept, args=(server, handler), daemon=True).start()
        threading.Thread(target=self._tick, daemon=True).start()

    # -- faults -----------------------------------------------------------------------
    def protective_stop(self):
        with self.lock:
            self.safety_bits = 1 << 2
            self.mode, self.velocity[:] = "idle", 0.0

    def emergency_stop(self):
        with self.lock:
            self.safety_bits = 1 << 7
            self.mode, self.velocity[:] = "idle", 0.0
            self.runtime_state = STOPPED

    def stop_program(self):
        """The program stops (a pendant's stop, a script error): runtime_state STOPPED."""
        with self.lock:
            self.runtime_state, self.script_state = STOPPED, 0
            self.mode, self.velocity[:] = "idle", 0.0

    def drop_receive(self):
        """Close the RTDE connections that never sent inputs (the receive interface's)."""
        for conn, kind in list(self.rtde_connections):
            if kind[0] == "receive":
                self._close(conn)

    def drop_control(self):
        """Close the RTDE connection that sends inputs (the control interface's)."""
        for conn, kind in list(self.rtde_connections):
            if kind[0] == "control":
                self._close(conn)

    def drop_all(self):
        for conn, _ in list(self.rtde_connections):
            self._close(conn)

    def freeze(self):
        with self.lock:
            self.frozen = (self._timestamp(), self.pose.copy())

    def zeros(self):
        with self.lock:
            self.pose_zeros = True

    def close(self):
        self._stop.set()
        for server in self._servers:
            server.close()
        self.drop_all()

    # -- the arm --------------------------------------------------------------------------
    def _timestamp(self) -> float:
        return time.monotonic() - self.t0

    def _tick(self):
        dt = 1.0 / self.rate_hz
        while not self._stop.is_set():
            with self.lock:
                if self.mode == "servo":
                    alpha = min(1.0, dt / max(self.lookahead, dt))
                    self.pose += alpha * (self.target - self.pose)
                elif self.mode == "speed" and self._timestamp() < self.velocity_until:
                    self.pose += self.velocity * dt
                elif self.mode == "move":  # moveL: a straight line at its speed, then done
                    gap = self.move_goal - self.pose
                    reach = self.move_speed * dt
                    distance = float(np.linalg.norm(gap[:3]))
                    if distance <= reach:
                        self.pose, self.mode, self.script_state = self.move_goal.copy(), "idle", 2
                    else:
                        self.pose += gap * (reach / distance)
                self._script_step()
            time.sleep(dt)

    def _script_step(self):
        """One cycle of ur_rtde's control script's main loop (under the lock)."""
        if self.runtime_state != PLAYING:
            return
        if self.watchdog_s and self._timestamp() - self.last_package > self.watchdog_s:
            self.watchdog_fired = self._timestamp()
            self.runtime_state, self.script_state = STOPPED, 0  # the arm stops
            self.mode, self.velocity[:] = "idle", 0.0
            return
        cmd = int(self.inputs.get("input_int_register_0", 0))
        if cmd in REALTIME:
            self._process(cmd)
            self.script_state = 1
        elif cmd == 0:
            self.executing, self.script_state = False, 1
        elif not self.executing:
            self.executing = True
            self._process(cmd)
            if cmd == STOP_SCRIPT:
                self.runtime_state, self.script_state = STOPPED, 0
                self.mode = "idle"
            elif cmd != MOVEL:  # a moveL is done when it arrives (the tick says so)
                self.script_state = 2

    def _process(self, cmd: int):
        d = [self.inputs.get(f"input_double_register_{i}", 0.0) for i in range(11)]
        if self.safety_bits != 1 and cmd in (SERVOL, SPEEDL):
            return  # a stopped robot does not move
        if cmd == SERVOL:
            self.mode, self.target = "servo", np.array(d[:6])
            self.lookahead = max(d[9], 0.002)
        elif cmd == SPEEDL:
            self.mode, self.velocity = "speed", np.array(d[:6])
            self.velocity_until = self._timestamp() + max(d[7], 1.0 / self.rate_hz)
        elif cmd in (SERVO_STOP, SPEED_STOP):
            self.mode, self.velocity[:] = "idle", 0.0
        elif cmd == MOVEL:
            self.mode, self.move_goal = "move", np.array(d[:6])
            self.move_speed = max(d[6], 1e-4)
        elif cmd == SET_WATCHDOG:  # the script's watchdog: no package for 1 / min_hz stops it
            self.watchdog_s = 1.0 / max(d[0], 1e-3)

    def value(self, name: str):
        """A variable's value now (under the lock)."""
        if self.frozen is not None and name in ("timestamp", "actual_TCP_pose"):
            return self.frozen[0] if name == "timestamp" else self.frozen[1]
        if name == "timestamp":
            return self._timestamp()
        if name in ("actual_TCP_pose", "target_TCP_pose"):
            return np.zeros(6) if self.pose_zeros else self.pose
        if name == "runtime_state":
            return self.runtime_state
        if name == "robot_status_bits":
            return 1 | (2 if self.runtime_state == PLAYING else 0)  # power on, program running
        if name == "safety_status_bits":
            return self.safety_bits
        if name == "safety_mode":
            return 3 if self.safety_bits & 4 else 7 if self.safety_bits & 128 else 1
        if name == "robot_mode":
            return 7  # running
        if name == "output_int_register_0":
            return self.script_state
        if name == "speed_scaling" or name == "target_speed_fraction":
            return 1.0
        fmt = PACK[rtde_type(name)]
        zero = 0.0 if fmt[-1] == "d" else 0
        return [zero] * int(fmt[1]) if fmt[1].isdigit() else zero

    # -- the servers ----------------------------------------------------------------------
    def _accept(self, server, handler):
        while not self._stop.is_set():
            try:
                conn, _ = server.accept()
            except (TimeoutError, OSError):
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            threading.Thread(target=handler, args=(conn,), daemon=True).start()

    def _close(self, conn):
        try:
            conn.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        conn.close()

    def _dashboard(self, conn):
        f = conn.makefile("rwb", buffering=0)
        try:
            f.write(b"Connected: Universal Robots Dashboard Server\n")
            for line in f:
                text = line.decode().strip()
                v = self.version
                if text == "PolyscopeVersion":
                    reply = f"URSoftware {v[0]}.{v[1]}.{v[2]}.{v[3]} (Dec 24 2026)"
                elif text == "get serial number":
                    reply = "20265500001"
                elif text == "is in remote control":
                    reply = "true" if self.remote_control else "false"
                elif text == "stop":
                    self.stop_program()
                    reply = "Stopped"
                else:
                    reply = "ok"
                f.write(reply.encode() + b"\n")
        except (OSError, ValueError):
            pass
        finally:
            self._close(conn)

    def _script(self, conn):
        data = b""
        conn.settimeout(0.3)
        try:
            while True:  # ur_rtde sends the script and keeps the connection
                try:
                    chunk = conn.recv(65536)
                except TimeoutError:
                    if data:
                        break
                    continue
                if not chunk:
                    break
                data += chunk
        except OSError:
            pass
        if b"rtde_control" in data:
            with self.lock:
                self.scripts.append(data.decode(errors="replace"))
                self.runtime_state, self.script_state, self.executing = PLAYING, 1, False
                self.inputs["input_int_register_0"] = 0
                self.watchdog_s, self.watchdog_fired = 0.0, None

    def _rtde(self, conn):
        kind = ["receive"]  # a connection that sends input packages is the control one
        self.rtde_connections.append((conn, kind))
        outputs, frequency, recipes, started = [], 125.0, {}, threading.Event()

        def send(cmd: int, payload: bytes):
            conn.sendall(struct.pack(">HB", 3 + len(payload), cmd) + payload)

        def stream():
            period = 1.0 / frequency
            while not self._stop.is_set() and started.is_set():
                with self.lock:
                    values = [(rtde_type(n), self.value(n)) for n in outputs]
                payload = b"\x01" + b"".join(
                    struct.pack(PACK[t], *np.atleast_1d(v).tolist()) if t.startswith("VECTOR")
                    else struct.pack(PACK[t], v) for t, v in values)  # fmt: skip
                try:
                    send(ord("U"), payload)
                except OSError:
                    return
                time.sleep(period)

        try:
            while True:
                size, cmd = struct.unpack(">HB", _recv_exact(conn, 3))
                body = _recv_exact(conn, size - 3)
                if cmd == ord("V"):
                    send(ord("V"), b"\x01")
                elif cmd == ord("v"):
                    send(ord("v"), struct.pack(">IIII", *self.version))
                elif cmd == ord("O"):
                    frequency = struct.unpack(">d", body[:8])[0]
                    outputs = [n for n in body[8:].decode().split(",") if n]
                    send(ord("O"), b"\x01" + ",".join(rtde_type(n) for n in outputs).encode())
                elif cmd == ord("I"):
                    names = [n for n in body.decode().split(",") if n]
                    recipes[len(recipes) + 1] = names
                    send(ord("I"), bytes([len(recipes)])
                         + ",".join(rtde_type(n) for n in names).encode())  # fmt: skip
                elif cmd == ord("S"):
                    send(ord("S"), b"\x01")
                    started.set()
                    threading.Thread(target=stream, daemon=True).start()
                elif cmd == ord("P"):
                    started.clear()
                    send(ord("P"), b"\x01")
                elif cmd == ord("U"):
                    kind[0] = "control"
                    names = recipes.get(body[0], [])
                    offset, values = 1, {}
                    for name in names:
                        fmt = PACK[rtde_type(name)]
                        n = struct.calcsize(fmt)
                        part = struct.unpack(fmt, body[offset : offset + n])
                        values[name] = part[0] if len(part) == 1 else part
                        offset += n
                    with self.lock:
                        self.inputs.update(values)
                        self.last_package = self._timestamp()
                        cmd = int(values.get("input_int_register_0", 0))
                        if cmd:  # every command package the client sent (not the clears)
                            doubles = [float(values.get(f"input_double_register_{i}", 0.0))
                                       for i in range(11)]  # fmt: skip
                            self.commands.append((self._timestamp(), cmd, doubles))
                            servos = sum(c == SERVOL for _, c, _ in self.commands)
                            if 0 < self.protective_stop_after <= servos:
                                self.safety_bits, self.mode = 1 << 2, "idle"
        except (ConnectionError, OSError, struct.error):
            pass
        finally:
            started.clear()
            self._close(conn)
            self.rtde_connections[:] = [c for c in self.rtde_connections if c[0] is not conn]


class EmulatorProcess:
    """The emulator in a process of its own (ur_rtde's calls hold the GIL while they wait
    on the wire, so client and controller cannot share one interpreter); its faults and
    state through its stdin and stdout, one line each."""

    def __init__(self, host: str, **settings):
        import json
        import subprocess
        import sys

        self.host = host
        self.proc = subprocess.Popen(
            [sys.executable, __file__, host, json.dumps(settings)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True, bufsize=1)  # fmt: skip
        if self.proc.stdout.readline().strip() != "ready":
            raise RuntimeError(f"the UR emulator at {host} did not start")

    def call(self, what: str):
        import json

        self.proc.stdin.write(what + "\n")
        return json.loads(self.proc.stdout.readline())

    def state(self) -> dict:
        return self.call("state")

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.flush()
            try:
                self.proc.wait(timeout=5)
            except Exception:  # noqa: BLE001
                self.proc.kill()


def _serve(host: str, settings: dict) -> None:
    import json
    import sys

    emu = UREmulator(host, **settings)
    print("ready", flush=True)
    for line in sys.stdin:
        what = line.strip()
        if what == "quit":
            break
        if what == "state":
            with emu.lock:
                reply = {"pose": emu.pose.tolist(), "runtime_state": emu.runtime_state,
                         "t0": emu.t0, "safety_bits": emu.safety_bits,
                         "watchdog_s": emu.watchdog_s, "watchdog_fired": emu.watchdog_fired,
                         "protective_stop_after": emu.protective_stop_after,
                         "commands": [(t, c, v) for t, c, v in emu.commands],
                         "connections": [k[0] for _, k in emu.rtde_connections],
                         "scripts": len(emu.scripts)}  # fmt: skip
        elif what.startswith("set "):
            name, value = what[4:].split(" ", 1)
            setattr(emu, name, json.loads(value))
            reply = {"ok": True}
        else:
            getattr(emu, what)()
            reply = {"ok": True}
        print(json.dumps(reply), flush=True)
    emu.close()


if __name__ == "__main__":
    import json
    import sys

    _serve(sys.argv[1], json.loads(sys.argv[2]) if len(sys.argv) > 2 else {})
