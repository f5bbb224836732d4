"""Is there a UR controller at the address? Checked before ur_rtde is asked to connect.

ur_rtde has no connect timeout (measured with 1.6.5: a refused connection fails in 0.01 s,
no route in 3 s, a dropped SYN in 135 s, a peer that accepts and never answers blocks
forever), and its constructors hold the interpreter meanwhile. ``check_robot(host,
timeout_s)`` opens the dashboard port (29999) and the RTDE port (30004) itself, each
within `timeout_s`, and waits for the dashboard's greeting, so that each way of there
being no robot ends at once with one sentence that says what to check (core.rig.RigError).
"""

from __future__ import annotations

import socket

from drake_rodservo.core.rig import RigError

DASHBOARD, RTDE = 29999, 30004
CONNECT_TIMEOUT_S = 3.0


def check_robot(host: str, timeout_s: float = CONNECT_TIMEOUT_S) -> str:
    """The dashboard's greeting of the controller at `host`, or RigError naming what is
    wrong: refused, unreachable, no answer to the connection, or no greeting."""
    where = f"hardware.robot_host {host}"
    for port, what in ((DASHBOARD, "dashboard server"), (RTDE, "RTDE interface")):
        try:
            conn = socket.create_connection((host, port), timeout=timeout_s)
        except ConnectionRefusedError as e:
            raise RigError(f"{where}: the {what} (port {port}) refused the connection: is the "
                           "robot on and booted, and is this its address?") from e  # fmt: skip
        except TimeoutError as e:
            raise RigError(f"{where}: no answer from port {port} within {timeout_s:g} s (a "
                           "firewall, a cable, or the wrong address?)") from e  # fmt: skip
        except OSError as e:  # no route, unreachable network, a name that does not resolve
            raise RigError(f"{where}: cannot reach it ({e.strerror or e}): check the cable, "
                           "the network and the address") from e  # fmt: skip
        with conn:
            if port != DASHBOARD:
                continue
            conn.settimeout(timeout_s)
            try:
                greeting = conn.recv(256).decode(errors="replace").strip()
            except TimeoutError as e:
                raise RigError(f"{where}: port {port} accepted the connection but sent no "
                               f"greeting within {timeout_s:g} s: not a UR controller, or one "
                               "that hangs (restart it)") from e  # fmt: skip
            if "Universal Robots" not in greeting:
                raise RigError(f"{where}: port {port} answered {greeting[:60]!r}, not a UR "
                               "dashboard server")  # fmt: skip
    return greeting


def rtde_links(host: str) -> frozenset | None:
    """The local (address, port) ends of this process's TCP connections to `host`'s RTDE
    port (ur_rtde's control and receive links), or None where the system does not say
    (psutil denied). A link that ur_rtde closed and opened again has a new local end."""
    import psutil

    try:
        address = socket.gethostbyname(host)
        return frozenset(
            (c.laddr.ip, c.laddr.port) for c in psutil.Process().net_connections("tcp")
            if c.raddr and c.raddr.ip == address and c.raddr.port == RTDE
            and c.status == psutil.CONN_ESTABLISHED)  # fmt: skip
    except (psutil.Error, OSError):
        return None


def reconnected(before: frozenset | None, now: frozenset | None) -> str | None:
    """What changed between two `rtde_links`, said; None while the same links stand (or
    where either is unknown)."""
    if before is None or now is None or now == before:
        return None
    gone = sorted(port for _, port in before - now)
    new = sorted(port for _, port in now - before)
    return (f"a link to the robot (RTDE, port {RTDE}) was closed and opened again behind the "
            f"driver's back (local ports {gone} gone, {new} new): ur_rtde reconnects by "
            "itself; commands were lost, and a re-uploaded script drops the watchdog")  # fmt: skip
