"""Throw-away network-namespace "hosts" for multi-host graph tests and benchmarks.

A `Lan` is a few Linux network namespaces, one per host, each joined by a veth pair to one
bridge that lives in a namespace of its own (the switch). Every host has loopback up and one
address in a private test subnet 10.213.<k>.0/24 on its `eth0`; nothing else. The veth pairs are
created directly inside the host and switch namespaces, so no device ever appears in, and no
route or address is added to, the namespace of the process that builds the Lan: host traffic
stays between the hosts.

Faults: `link_down` / `link_up` switch a host's port on the bridge off and on (the host sees its
carrier drop, as when a Wi-Fi link goes); `throttle` puts a token-bucket rate limit (`tc qdisc
tbf`) on a host's outgoing traffic (this kernel has no `netem`). `kill_all` sends a signal to
every process in a host at once (a computer that loses power).

Names: every namespace is `<prefix><pid>-<host>` (pid: the process that built it), so a run
never meets another run's devices, and `remove_leftovers()` (called by `Lan.create`) deletes
the namespaces, and stops the processes inside them, of runs whose process is gone (a killed
test). `Lan.close()` removes everything of this run, also after a failure.

Needs root (CAP_SYS_ADMIN, CAP_NET_ADMIN) and iproute2 (`ip`, `tc`, `bridge`); `unavailable()` says in
one line why namespaces cannot be made here, or returns None.

DDS across the hosts: `Lan.dds_env()` gives the environment every node process of a host
needs: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (discovery beyond loopback), Fast DDS over UDPv4
only, and ROS_STATIC_PEERS with the other hosts' addresses where multicast discovery does not
reach across the bridge (`Lan.multicast_works()` measures it once per Lan).
"""

from __future__ import annotations

import errno
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "pripgt-"
NETNS_DIR = Path("/var/run/netns")
SWITCH = "sw"
_BRIDGE = "br0"


class NetnsError(RuntimeError):
    """An `ip`/`tc` command failed (one line: the command and its stderr)."""


def _run(argv: list[str], check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess:
    done = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    if check and done.returncode != 0:
        raise NetnsError(f"{' '.join(argv)}: {(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    return done


def unavailable() -> str | None:
    """Why network namespaces cannot be used here (one line), or None when they can."""
    for tool in ("ip", "tc", "bridge"):
        if shutil.which(tool) is None:
            return f"no `{tool}` command (apt-get install -y iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_SYS_ADMIN and CAP_NET_ADMIN)"
    name = f"{PREFIX}{os.getpid()}-probe"
    try:
        _run(["ip", "netns", "add", name])
    except (NetnsError, OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot create a network namespace: {exc}"
    try:
        _run(["ip", "-n", name, "link", "add", "v0", "type", "veth", "peer", "name", "v1"])
        _run(["ip", "-n", name, "link", "add", _BRIDGE, "type", "bridge"])
    except (NetnsError, subprocess.TimeoutExpired) as exc:
        return f"cannot create veth pairs or a bridge in a namespace: {exc}"
    finally:
        _run(["ip", "netns", "del", name], check=False)
    return None


def _ours() -> list[tuple[str, int]]:
    """(namespace, owner pid) of every namespace with our prefix."""
    names = [line.split()[0] for line in _run(["ip", "netns", "list"]).stdout.splitlines() if line.strip()]
    out = []
    for name in names:
        m = re.fullmatch(re.escape(PREFIX) + r"(\d+)-.+", name)
        if m:
            out.append((name, int(m.group(1))))
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError as exc:
        return exc.errno == errno.EPERM
    return True


def _delete(namespace: str) -> None:
    """Stop every process inside `namespace` (SIGKILL), then delete it (its devices go with it)."""
    for pid in _pids(namespace):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    _run(["ip", "netns", "del", namespace], check=False)


def _pids(namespace: str) -> list[int]:
    done = _run(["ip", "netns", "pids", namespace], check=False)
    return [int(p) for p in done.stdout.split() if p.isdigit()]


def remove_leftovers() -> list[str]:
    """Delete the namespaces (and stop the processes in them) of runs whose process is gone;
    returns their names."""
    gone = [name for name, pid in _ours() if not _pid_alive(pid)]
    for name in gone:
        _delete(name)
    return gone


@dataclass
class Host:
    """One namespace "computer": `address` on its eth0, its port `port` on the switch."""

    name: str
    namespace: str
    address: str
    port: str
    lan: Lan = field(repr=False)

    def wrap(self, argv: list[str]) -> list[str]:
        """argv run inside this host (`ip netns exec` keeps the pid: signals reach the program)."""
        return ["ip", "netns", "exec", self.namespace, *argv]

    def link_down(self) -> float:
        """Cut this host off the switch; returns the time (time.time()) the cut took effect."""
        _run(["ip", "-n", self.lan.switch, "link", "set", self.port, "down"])
        return time.time()

    def link_up(self) -> float:
        """Reconnect this host; returns the time the port came up (time.time())."""
        _run(["ip", "-n", self.lan.switch, "link", "set", self.port, "up"])
        return time.time()

    def throttle(self, rate_kbit: float, burst_bytes: int = 1600, latency_ms: float = 50.0) -> None:
        """Token-bucket limit on what this host sends (tc tbf on its eth0): `rate_kbit`, a
        bucket of `burst_bytes`, packets queued at most `latency_ms` (later ones dropped)."""
        self.unthrottle()
        _run(["tc", "-n", self.namespace, "qdisc", "add", "dev", "eth0", "root", "tbf",
              "rate", f"{rate_kbit:g}kbit", "burst", str(int(burst_bytes)), "latency", f"{latency_ms:g}ms"])

    def unthrottle(self) -> None:
        _run(["tc", "-n", self.namespace, "qdisc", "del", "dev", "eth0", "root"], check=False)

    def pids(self) -> list[int]:
        """Every process running inside this host."""
        return _pids(self.namespace)

    def kill_all(self, sig: int = signal.SIGKILL) -> list[int]:
        """Signal every process of this host at once; returns their pids."""
        pids = self.pids()
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        return pids


class Lan:
    """Hosts on one switch. Use `with Lan.create(["a", "b"]) as lan:` (closes on exit)."""

    def __init__(self, run: str, subnet: int, multicast: bool = True) -> None:
        self.run = run
        self.multicast = multicast  # False: the switch forwards no multicast
        self.subnet = subnet  # the k of 10.213.k.0/24
        self.switch = f"{run}-{SWITCH}"
        self.hosts: dict[str, Host] = {}
        self._multicast: bool | None = None
        self.closed = False

    @classmethod
    def create(cls, hosts: list[str], subnet: int | None = None, multicast: bool = True) -> Lan:
        """Remove leftovers of dead runs, then build the switch and `hosts` (names of at most 8
        characters: a-z, 0-9, '-'); multicast=False: a switch that forwards no multicast (as
        many Wi-Fi networks; discovery then needs static peers). NetnsError when a step fails
        (nothing is left behind)."""
        if not hosts or len(set(hosts)) != len(hosts):
            raise ValueError(f"need distinct host names, got {hosts}")
        for name in hosts:
            if not re.fullmatch(r"[a-z0-9][a-z0-9-]{0,7}", name) or name == SWITCH:
                raise ValueError(f"host name {name!r}: 1-8 of a-z 0-9 -, not {SWITCH!r}")
        if len(hosts) > 250:
            raise ValueError("at most 250 hosts")
        remove_leftovers()
        run = f"{PREFIX}{os.getpid()}-{random.randrange(16**4):04x}"
        lan = cls(run, random.randrange(1, 255) if subnet is None else int(subnet), multicast)
        try:
            _run(["ip", "netns", "add", lan.switch])
            _run(["ip", "-n", lan.switch, "link", "add", _BRIDGE, "type", "bridge", "stp_state", "0",
                  "forward_delay", "0", "mcast_snooping", "1" if multicast else "0"])
            _run(["ip", "-n", lan.switch, "link", "set", _BRIDGE, "up"])
            for k, name in enumerate(hosts):
                lan._add_host(name, k)
        except BaseException:
            lan.close()
            raise
        return lan

    def _add_host(self, name: str, k: int) -> None:
        ns, port, address = f"{self.run}-{name}", f"p{k}", f"10.213.{self.subnet}.{k + 1}"
        _run(["ip", "netns", "add", ns])
        _run(["ip", "-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", port, "netns", self.switch])
        _run(["ip", "-n", self.switch, "link", "set", port, "master", _BRIDGE])
        _run(["ip", "-n", self.switch, "link", "set", port, "up"])
        _run(["ip", "-n", ns, "addr", "add", f"{address}/24", "dev", "eth0"])
        _run(["ip", "-n", ns, "link", "set", "eth0", "up"])
        _run(["ip", "-n", ns, "link", "set", "lo", "up"])
        if not self.multicast:  # the switch forwards no multicast to this port
            _run(["bridge", "-n", self.switch, "link", "set", "dev", port, "mcast_flood", "off"])
        self.hosts[name] = Host(name, ns, address, port, self)

    def __getitem__(self, name: str) -> Host:
        return self.hosts[name]

    def __enter__(self) -> Lan:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop every process in the hosts and delete all namespaces of this run."""
        if self.closed:
            return
        self.closed = True
        for name in [n for n, _ in _ours() if n.startswith(self.run + "-")]:
            _delete(name)

    # ------------------------------------------------------------------ DDS
    def multicast_works(self) -> bool:
        """Whether a UDP multicast datagram sent on one host's eth0 reaches another host (what
        Fast DDS' default discovery needs). Measured once, with the first two hosts."""
        if self._multicast is None:
            self._multicast = len(self.hosts) < 2 or self._probe_multicast()
        return self._multicast

    def _probe_multicast(self) -> bool:
        a, b = list(self.hosts.values())[:2]
        group, port = "239.255.213.7", 7913 + random.randrange(1000)
        recv = ("import socket,struct,sys\n"
                "s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\n"
                "s.setsockopt(socket.SOL_SOCKET,socket.SO_REUSEADDR,1)\n"
                f"s.bind(('',{port}))\n"
                f"s.setsockopt(socket.IPPROTO_IP,socket.IP_ADD_MEMBERSHIP,socket.inet_aton('{group}')"
                f"+socket.inet_aton('{b.address}'))\n"
                "print('ready',flush=True)\ns.settimeout(3)\n"
                "try:\n data=s.recv(64)\nexcept OSError:\n data=b''\n"
                "print('got' if data==b'pripg' else 'none',flush=True)\n")
        send = ("import socket,time\n"
                "s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\n"
                f"s.setsockopt(socket.IPPROTO_IP,socket.IP_MULTICAST_IF,socket.inet_aton('{a.address}'))\n"
                "s.setsockopt(socket.IPPROTO_IP,socket.IP_MULTICAST_TTL,1)\n"
                f"for _ in range(20):\n s.sendto(b'pripg',('{group}',{port}))\n time.sleep(0.1)\n")
        listener = subprocess.Popen(b.wrap([sys.executable, "-c", recv]), stdout=subprocess.PIPE, text=True)
        try:
            if listener.stdout.readline().strip() != "ready":
                return False
            _run(a.wrap([sys.executable, "-c", send]), check=False, timeout=10)
            out, _ = listener.communicate(timeout=10)
            return out.strip() == "got"
        finally:
            if listener.poll() is None:
                listener.kill()
                listener.wait()

    def dds_env(self, host: str) -> dict[str, str]:
        """Environment for ROS 2 node processes on `host`: discovery beyond loopback, UDPv4 only,
        static peers where multicast does not work."""
        env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
        if not self.multicast_works():
            env["ROS_STATIC_PEERS"] = ";".join(h.address for n, h in self.hosts.items() if n != host)
        return env

