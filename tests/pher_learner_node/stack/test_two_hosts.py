"""A run over two hosts: ``run_stack --role learner`` on one, ``run_stack --role sims`` on the other.

The two hosts are two network namespaces this test creates (root only), joined by a veth pair with
their own addresses, learner host ``a`` and sim host ``b``. ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` forces
the network path (the namespaces share /dev/shm, so Fast DDS would otherwise take shared memory and
the test would prove nothing), and a tcpdump on the veth shows the traffic. Another tcpdump on eth0
(when there is one) must see no UDP packet at all. The namespaces are always deleted at teardown.

- subnet discovery (multicast on the veth): FetchReach learns to >= 0.9 from host b's sims alone.
- static peers and the discovery server (no multicast route, 0 multicast packets on the veth): host b's
  sims join and deliver every training episode.
- on localhost (no root needed): a sims host that joins after the first epoch is used at once.
- on localhost: a sims host that disappears costs only its open episodes (dropped, counted).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from pher_learner_node.stack.guardian import ABORT_GRACE_S
from tests.harness.processes import marked_processes
from tests.harness.waiting import wait_for

pytestmark = pytest.mark.dds
ROOT = Path(__file__).resolve().parents[3]
RUN_STACK = str(ROOT / "scripts" / "run_stack.py")
DISCOVERY_SERVER = str(ROOT / "scripts" / "discovery_server.py")
KEY = "two-hosts-test-key-0123456789"
SERVER_PORT = 11811


@dataclass(frozen=True)
class Hosts:
    """Two namespaces ``a`` (learner) and ``b`` (sims) on one veth link."""

    a: str
    b: str
    link_a: str
    link_b: str
    address_a: str
    address_b: str

    def exec(self, namespace: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", namespace, *argv]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def _delete_namespaces(*names: str) -> None:
    for name in names:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)  # deletes its veth end too


def make_hosts(multicast: bool) -> Iterator[Hosts]:
    if os.geteuid() != 0:
        pytest.skip("needs root: the test creates network namespaces and a veth pair")
    for tool in ("ip", "tcpdump"):
        if shutil.which(tool) is None:
            pytest.skip(f"needs `{tool}` (Debian: apt-get install iproute2 tcpdump)")
    tag = f"{os.getpid() % 100000}"
    subnet = f"10.{200 + os.getpid() % 50}.{os.getpid() % 250}"
    hosts = Hosts(f"pher_a{tag}", f"pher_b{tag}", f"pa{tag}", f"pb{tag}", f"{subnet}.1", f"{subnet}.2")
    _delete_namespaces(hosts.a, hosts.b)
    try:
        _ip("netns", "add", hosts.a)
        _ip("netns", "add", hosts.b)
        _ip("link", "add", hosts.link_a, "type", "veth", "peer", "name", hosts.link_b)
        for namespace, link, address in (
            (hosts.a, hosts.link_a, hosts.address_a),
            (hosts.b, hosts.link_b, hosts.address_b),
        ):
            _ip("link", "set", link, "netns", namespace)
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", link)
            _ip("-n", namespace, "link", "set", link, "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
            if multicast:  # SPDP multicast goes out of the veth (a namespace has no default route)
                _ip("-n", namespace, "route", "add", "224.0.0.0/4", "dev", link)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as error:
        _delete_namespaces(hosts.a, hosts.b)
        pytest.skip(f"cannot create network namespaces here: {error}")
    try:
        yield hosts
    finally:
        _delete_namespaces(hosts.a, hosts.b)
        subprocess.run(["ip", "link", "del", hosts.link_a], capture_output=True, timeout=10)  # if it escaped


@pytest.fixture
def multicast_hosts() -> Iterator[Hosts]:
    yield from make_hosts(multicast=True)


@pytest.fixture
def unicast_hosts() -> Iterator[Hosts]:
    yield from make_hosts(multicast=False)


class Capture:
    """tcpdump of UDP on one interface into a pcap; ``packets(filter)`` reads it back after stop()."""

    def __init__(self, argv_prefix: list[str], interface: str, path: Path) -> None:
        self.path = path
        self.process = subprocess.Popen(
            [*argv_prefix, "tcpdump", "-i", interface, "-n", "-U", "-w", str(path), "udp"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        wait_for(path.exists, 10.0, f"tcpdump on {interface} opens {path.name}")

    def stop(self) -> None:
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=5)

    def packets(self, expression: str = "") -> int:
        result = subprocess.run(["tcpdump", "-n", "-r", str(self.path), *expression.split()],
                                capture_output=True, text=True, timeout=60)  # fmt: skip
        return len(result.stdout.splitlines())


@pytest.fixture
def eth0_capture(tmp_path: Path) -> Iterator[Capture | None]:
    """Everything UDP on eth0 while the test runs (the project's loopback rule), when there is an eth0."""
    if shutil.which("tcpdump") is None or not Path("/sys/class/net/eth0").exists():
        yield None
        return
    capture = Capture([], "eth0", tmp_path / "eth0.pcap")
    try:
        yield capture
    finally:
        capture.stop()


def environment() -> dict[str, str]:
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "PHER_STACK_KEY": KEY}
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)  # run_stack --discovery sets it in the namespaces
    return env


def stack_argv(role: str, host: str, sims: int, epochs: int, out: Path, discovery: list[str]) -> list[str]:
    return [sys.executable, RUN_STACK, "--role", role, "--run-id", "t1", "--host-label", host, "--num-sims", str(sims),
            "--env", "FetchReach-v4", "--epochs", str(epochs), "--out", str(out), "--no-progress", "--no-plot",
            *discovery]  # fmt: skip


def finish(learner, sims, learner_dir: Path, sims_dir: Path, timeout: float) -> dict:
    """Wait for both hosts (the sims host stops when the learner reports its last epoch); the learner's summary."""
    assert learner.wait(timeout=timeout) == 0, (
        learner.log()[-3000:] + (learner_dir / "logs" / "learner.log").read_text()[-3000:]
    )
    assert sims.wait(timeout=60) == 0, sims.log()[-3000:]
    summary = json.loads((learner_dir / "summary.json").read_text())
    assert (
        summary["reason"] == "finished" and json.loads((sims_dir / "summary.json").read_text())["reason"] == "finished"
    )
    assert all(code == 0 for code in summary["stop_exit_codes"].values()), summary
    return summary


def assert_no_udp_on_eth0(capture: Capture | None) -> None:
    if capture is not None:
        capture.stop()
        assert capture.packets("not port 53 and not port 123") == 0, "DDS traffic left the test's namespaces"


@pytest.mark.slow
def test_fetch_reach_learns_from_the_sims_of_a_second_host(
    multicast_hosts: Hosts, eth0_capture, spawn, tmp_path: Path
) -> None:
    hosts = multicast_hosts
    veth = Capture(hosts.exec(hosts.b, []), hosts.link_b, tmp_path / "veth.pcap")
    learner_dir, sims_dir = tmp_path / "learner", tmp_path / "sims"
    discovery = ["--discovery", "subnet"]
    learner = spawn(hosts.exec(hosts.a, stack_argv("learner", "hosta", 0, 5, learner_dir, discovery)), "learner_host",
                    env=environment())  # fmt: skip
    sims = spawn(hosts.exec(hosts.b, stack_argv("sims", "hostb", 2, 5, sims_dir, discovery)), "sims_host",
                 env=environment())  # fmt: skip
    summary = finish(learner, sims, learner_dir, sims_dir, timeout=400)  # a hang guard, not a budget
    veth.stop()
    rows = list(csv.DictReader((learner_dir / "progress.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4, 5]
    assert float(rows[-1]["test_success"]) >= 0.9, rows
    # every training episode came over the veth from host b (host a has no training sim)
    assert set(summary["episodes_per_host"]) == {"hostb"}, summary
    assert summary["episodes_per_host"]["hostb"] >= int(rows[-1]["episodes"]) == 200
    between = f"host {hosts.address_a} and host {hosts.address_b}"
    assert veth.packets(between) > 5000, "the step stream should be unicast over the veth"
    assert veth.packets("dst net 224.0.0.0/4") > 0  # subnet discovery: SPDP multicast on the veth
    assert_no_udp_on_eth0(eth0_capture)


@pytest.mark.slow
@pytest.mark.parametrize(("mode", "packed"), [("static", True), ("server", False)], ids=["static_packed", "server"])
def test_sims_join_without_multicast(
    mode: str, packed: bool, unicast_hosts: Hosts, eth0_capture, spawn, tmp_path: Path
) -> None:
    """Static discovery runs the sims host's two sims in one process (``--envs-per-process 2``): its step and
    command batches cross the veth between the two namespaces, as a packed sims host's do between machines."""
    hosts = unicast_hosts
    veth = Capture(hosts.exec(hosts.b, []), hosts.link_b, tmp_path / "veth.pcap")
    if mode == "static":
        learner_discovery = ["--discovery", "static", "--peers", hosts.address_b]
        sims_discovery = ["--discovery", "static", "--peers", hosts.address_a]
    else:
        server = f"{hosts.address_a}:{SERVER_PORT}"
        spawn(hosts.exec(hosts.a, [sys.executable, DISCOVERY_SERVER, "--address", hosts.address_a, "--port",
                                   str(SERVER_PORT)]), "discovery_server")  # fmt: skip
        learner_discovery = sims_discovery = ["--discovery", "server", "--discovery-server", server]
    learner_dir, sims_dir = tmp_path / "learner", tmp_path / "sims"
    learner = spawn(hosts.exec(hosts.a, stack_argv("learner", "hosta", 0, 1, learner_dir, learner_discovery)),
                    "learner_host", env=environment())  # fmt: skip
    packing = ["--envs-per-process", "2"] if packed else []
    sims = spawn(hosts.exec(hosts.b, [*stack_argv("sims", "hostb", 2, 1, sims_dir, sims_discovery), *packing]),
                 "sims_host", env=environment())  # fmt: skip
    summary = finish(learner, sims, learner_dir, sims_dir, timeout=300)
    veth.stop()
    assert summary["env_steps"] == 2000 and summary["episodes_per_host"]["hostb"] >= 40, summary
    assert veth.packets(f"host {hosts.address_a} and host {hosts.address_b}") > 1000
    assert veth.packets("dst net 224.0.0.0/4") == 0, "no multicast route, no multicast"
    children = json.loads((sims_dir / "supervisor.json").read_text())["children"]
    assert list(children) == (
        ["t1_hostb_fetch_reach_b0"] if packed else ["t1_hostb_fetch_reach_0", "t1_hostb_fetch_reach_1"]
    )
    assert_no_udp_on_eth0(eth0_capture)


EPOCHS_JOINING = 24
# 400 env steps an epoch (2 cycles of 4 episodes) and one test episode: the run is counted in env steps
SMALL_EPOCHS = ["--train.cycles_per_epoch", "2", "--train.test_episodes", "1"]


def test_a_sims_host_joining_mid_run_is_used_at_once_on_localhost(spawn, tmp_path: Path) -> None:
    """No root needed. The learner and policy are given no ``sim_ids``: they discover their sims (no
    ParameterUninitializedException), so a learner host trains whatever sims join.

    24 small epochs (9,600 env steps): the learner host's one sim can finish a short run before the sims host
    has started its sim on a slow CI runner (a start-up race, not a join failure), so the 9,200 steps after
    epoch 1 outlast that start-up (about 1,200 steps' time here, and a run of 4,000 steps after epoch 1 was
    once too short on CI)."""
    learner_dir, sims_dir = tmp_path / "learner", tmp_path / "sims"
    learner = spawn([*stack_argv("learner", "hosta", 1, EPOCHS_JOINING, learner_dir, []), *SMALL_EPOCHS],
                    "learner_host")  # fmt: skip
    # epoch 1 done with the learner host's sim
    wait_for(
        lambda: rows(learner_dir / "progress.csv"), 120.0, "the learner host's epoch 1", processes=[learner],
        interval=0.2,
    )  # fmt: skip
    sims = spawn([*stack_argv("sims", "hostb", 1, EPOCHS_JOINING, sims_dir, []), *SMALL_EPOCHS], "sims_host")
    summary = finish(learner, sims, learner_dir, sims_dir, timeout=400)
    assert summary["env_steps"] == 400 * EPOCHS_JOINING, summary
    per_host = summary["episodes_per_host"]
    assert set(per_host) == {"hosta", "hostb"} and per_host["hostb"] > 0, per_host
    children = json.loads((sims_dir / "supervisor.json").read_text())["children"]
    assert list(children) == ["t1_hostb_fetch_reach_0"]


def rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines())) if path.is_file() else []


@pytest.mark.parametrize("packed", [False, True], ids=["a_process_per_sim", "both_sims_in_one_process"])
def test_a_sims_host_that_disappears_costs_only_its_open_episodes(
    ros_node, spawn, tmp_path: Path, packed: bool
) -> None:
    """No root needed: the sims host is SIGKILLed mid-run (its sims get SIGTERM from PR_SET_PDEATHSIG); the
    learner drops their open episodes as incomplete and trains on with the learner host's own sim. Packed
    (``--envs-per-process 2``), the learner sees the sims leave by their batch topic losing its publisher."""
    from std_msgs.msg import Float64MultiArray

    from pher_msgs_py import LearnerStats
    from pher_msgs_py.qos_profiles import STATS_QOS
    from pher_msgs_py.stats import host_counts_from_msg
    from pher_msgs_py.topics import LEARNER_HOSTS_TOPIC, LEARNER_STATS_TOPIC
    from tests.harness.waiting import spin_until

    stats: list[LearnerStats] = []
    hosts: list[dict[str, int]] = []
    ros_node.create_subscription(Float64MultiArray, LEARNER_STATS_TOPIC,
                                 lambda m: stats.append(LearnerStats.from_msg(m)), STATS_QOS)  # fmt: skip
    ros_node.create_subscription(Float64MultiArray, LEARNER_HOSTS_TOPIC,
                                 lambda m: hosts.append(host_counts_from_msg(m)), STATS_QOS)  # fmt: skip
    learner = spawn(stack_argv("learner", "hosta", 1, 50, tmp_path / "learner", []), "learner_host")
    packing = ["--envs-per-process", "2"] if packed else []
    sims = spawn([*stack_argv("sims", "hostb", 2, 50, tmp_path / "sims", []), *packing], "sims_host")
    assert spin_until(ros_node, lambda: bool(hosts) and hosts[-1].get("hostb", 0) >= 4, 120.0), learner.log()[-2000:]
    sims.send(signal.SIGKILL)
    sims.wait(timeout=10)
    # the orphans stop on their own (the kernel's SIGTERM, then the guardian's escalation): none may live on
    # into the next test on this domain id (a sim hung with the GIL held ignores SIGTERM, see test_guardian)
    wait_for(
        lambda: not marked_processes(sims.marker), 10.0 + ABORT_GRACE_S + 5.0, "every process of the sims host ends",
        describe=lambda: [log.read_text() for log in (tmp_path / "sims").glob("**/guardian.log")], interval=0.1,
    )  # fmt: skip
    before = stats[-1]
    # host b's sims were mid-episode (lockstep never rests between episodes): dropped once gone from the graph
    cut = 2 if packed else 1  # packed, both envs go at once (each sim alone may have been between episodes)
    assert spin_until(ros_node, lambda: stats[-1].dropped_incomplete >= before.dropped_incomplete + cut, 30.0), stats[
        -1
    ]
    gone = hosts[-1]["hostb"]
    assert spin_until(ros_node, lambda: stats[-1].episodes_stored >= before.episodes_stored + 5, 90.0), stats[-1]
    assert hosts[-1]["hostb"] == gone and hosts[-1]["hosta"] > 0
    assert stats[-1].transitions_stored == 50 * stats[-1].episodes_stored  # no partial episode got in
    learner.send(signal.SIGINT)
    assert learner.wait(timeout=120) == 0, learner.log()[-3000:]
