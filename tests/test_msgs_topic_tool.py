"""pack_topic (pack_msgs_py.topic_tool): messages as ros2 topic echo's YAML, and the commands over DDS.

The YAML tests need no DDS. The DDS tests start one publisher process (a latched std_msgs/String and
a 10 Hz sensor-data PointCloud2) and run the installed ``pack_topic`` console script against it in
separate processes, on a ROS domain of their own.

Domain: the brief asked for ROS_DOMAIN_ID 233..240, apart from the other test files (which use 1..232),
but Fast DDS cannot map a domain over 232 to UDP ports and ends the process while the first node is
created. So 1..9 (by pid), which only test_cell_report_disk_full shares, and the topics live under a
namespace of this test process (``/topic_tool_test_<pid>``): a test run on the same domain at the same
time neither sees its topics in this file's checks nor finds cell topics of this file's.
"""

from __future__ import annotations

import math
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from pack_msgs_py import cloud_to_msg, latched_qos, pose_stamped, sensor_data_qos
from pack_msgs_py.topic_tool import (
    TopicToolError,
    choose_qos,
    import_message_type,
    message_to_yaml,
    rate_statistics,
)

DOMAIN_ID = 1 + os.getpid() % 9  # 1..9: see the module docstring
PACK_TOPIC = Path(sys.executable).parent / "pack_topic"
NAMESPACE = f"topic_tool_test_{os.getpid()}"
LATCHED_TOPIC = f"/{NAMESPACE}/latched"
CLOUD_TOPIC = f"/{NAMESPACE}/cloud"
RUN_TIMEOUT_S = 60.0  # a hung tool fails the test instead of hanging it
DISCOVERY_S = "10"  # the tool's --timeout: it returns as soon as the topic is seen


# --- message_to_yaml, no DDS -----------------------------------------------------------------


def test_pose_stamped_prints_nested_fields_indented() -> None:
    msg = pose_stamped((0.5, -0.25, 0.125), (0.0, 0.0, 0.0, 1.0), frame_id="box", stamp=(12, 500))
    assert message_to_yaml(msg) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 12\n"
        "    nanosec: 500\n"
        "  frame_id: box\n"
        "pose:\n"
        "  position:\n"
        "    x: 0.5\n"
        "    y: -0.25\n"
        "    z: 0.125\n"
        "  orientation:\n"
        "    x: 0.0\n"
        "    y: 0.0\n"
        "    z: 0.0\n"
        "    w: 1.0\n"
    )


def test_pointcloud2_prints_its_layout_and_the_data_as_a_byte_count() -> None:
    xyz = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [0.0, 0.0, 0.1]], np.float32)
    rgb = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    msg = cloud_to_msg(xyz, rgb, {"affordance": np.array([0.5, 1.0, 0.0], np.float32)}, stamp=(3, 4))
    assert message_to_yaml(msg) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 3\n"
        "    nanosec: 4\n"
        "  frame_id: box\n"
        "height: 1\n"
        "width: 3\n"
        "fields:\n"
        "- name: x\n"
        "  offset: 0\n"
        "  datatype: 7\n"
        "  count: 1\n"
        "- name: y\n"
        "  offset: 4\n"
        "  datatype: 7\n"
        "  count: 1\n"
        "- name: z\n"
        "  offset: 8\n"
        "  datatype: 7\n"
        "  count: 1\n"
        "- name: rgb\n"
        "  offset: 12\n"
        "  datatype: 7\n"
        "  count: 1\n"
        "- name: affordance\n"
        "  offset: 16\n"
        "  datatype: 7\n"
        "  count: 1\n"
        "is_bigendian: false\n"
        "point_step: 20\n"
        "row_step: 60\n"
        "data: <60 bytes>\n"
        "is_dense: true\n"
    )


def test_an_empty_cloud_still_counts_its_bytes() -> None:
    msg = cloud_to_msg(np.zeros((0, 3), np.float32))
    assert "data: <0 bytes>\n" in message_to_yaml(msg)


def test_diagnostic_array_prints_message_sequences_bytes_and_quoted_strings() -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msg = DiagnosticArray()
    msg.header.frame_id = ""
    msg.status = [
        DiagnosticStatus(
            level=b"\x01",
            name="/sim_node",
            message="present rejected: unknown item 'durian'",
            hardware_id="packing_cell",
            values=[KeyValue(key="heartbeat", value="3"), KeyValue(key="last_problem", value="")],
        ),
        DiagnosticStatus(level=b"\x00", name="/packer_node", message="ok", hardware_id="packing_cell"),
    ]
    assert message_to_yaml(msg) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 0\n"
        "    nanosec: 0\n"
        "  frame_id: ''\n"
        "status:\n"
        '- level: "\\x01"\n'
        "  name: /sim_node\n"
        "  message: 'present rejected: unknown item ''durian'''\n"
        "  hardware_id: packing_cell\n"
        "  values:\n"
        "  - key: heartbeat\n"
        "    value: '3'\n"
        "  - key: last_problem\n"
        "    value: ''\n"
        '- level: "\\0"\n'
        "  name: /packer_node\n"
        "  message: ok\n"
        "  hardware_id: packing_cell\n"
        "  values: []\n"
    )


def test_short_arrays_are_lists_long_ones_are_summarised_and_floats_read_like_ros2() -> None:
    from std_msgs.msg import Float32MultiArray, String, UInt8MultiArray

    short = Float32MultiArray(data=[0.5, math.nan, math.inf, -math.inf, 1e-5])
    assert message_to_yaml(short) == (
        "layout:\n"
        "  dim: []\n"
        "  data_offset: 0\n"
        "data:\n"
        "- 0.5\n"
        "- .nan\n"
        "- .inf\n"
        "- -.inf\n"
        "- 9.999999747378752e-06\n"  # float32 1e-5, as ros2 prints it
    )
    long_floats = Float32MultiArray(data=[i / 2 for i in range(40)])
    assert message_to_yaml(long_floats).endswith(
        "data: <float32[40]> [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, ...]\n"
    )
    exactly_32 = UInt8MultiArray(data=list(range(32)))
    assert message_to_yaml(exactly_32).count("\n- ") == 32
    long_bytes = UInt8MultiArray(data=list(range(200, 256)))
    assert message_to_yaml(long_bytes).endswith(
        "data: <uint8[56]> [200, 201, 202, 203, 204, 205, 206, 207, ...]\n"
    )
    assert message_to_yaml(String(data="order 7: done")) == "data: 'order 7: done'\n"
    assert message_to_yaml(String(data="hello")) == "data: hello\n"


def test_import_message_type_names_what_is_missing() -> None:
    from sensor_msgs.msg import PointCloud2

    assert import_message_type("sensor_msgs/msg/PointCloud2") is PointCloud2
    assert import_message_type("sensor_msgs/PointCloud2") is PointCloud2
    with pytest.raises(TopicToolError, match=r"'no_such_msgs/msg/Thing'.*package 'no_such_msgs'"):
        import_message_type("no_such_msgs/msg/Thing")
    with pytest.raises(TopicToolError, match=r"std_msgs\.msg has no message 'Nope'"):
        import_message_type("std_msgs/msg/Nope")
    with pytest.raises(TopicToolError, match="not a message type"):
        import_message_type("std_msgs")


def test_echo_qos_follows_the_publishers() -> None:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    latched, notes = choose_qos([latched_qos()])
    assert (latched.reliability, latched.durability) == (
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.TRANSIENT_LOCAL,
    )
    assert notes == []
    sensor, _ = choose_qos([sensor_data_qos()])
    assert (sensor.reliability, sensor.durability) == (
        ReliabilityPolicy.BEST_EFFORT,
        DurabilityPolicy.VOLATILE,
    )
    mixed, notes = choose_qos([latched_qos(), sensor_data_qos()])
    assert (mixed.reliability, mixed.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    assert len(notes) == 2
    none, _ = choose_qos([])
    assert none.reliability == ReliabilityPolicy.BEST_EFFORT
    forced, _ = choose_qos([latched_qos()], "best_effort")
    assert (forced.reliability, forced.durability) == (
        ReliabilityPolicy.BEST_EFFORT,
        DurabilityPolicy.TRANSIENT_LOCAL,
    )
    with pytest.raises(ValueError):
        choose_qos([], "sometimes")


def test_rate_statistics_as_ros2_topic_hz_computes_them() -> None:
    assert rate_statistics([1.0]) is None
    rate, low, high, std, window = rate_statistics([0.0, 0.1, 0.3, 0.4])
    assert rate == pytest.approx(10.0 / 1.333333, rel=1e-5)
    assert (low, high, window) == (pytest.approx(0.1), pytest.approx(0.2), 4)
    assert std == pytest.approx(math.sqrt(((0.1 - 0.4 / 3) ** 2 * 2 + (0.2 - 0.4 / 3) ** 2) / 3))


# --- the commands over DDS -------------------------------------------------------------------

PUBLISHER = """
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from pack_msgs_py import cloud_to_msg, latched_qos, sensor_data_qos

rclpy.init()
node = Node("topic_tool_test_publisher")
latched = node.create_publisher(String, NAMESPACE + "/latched", latched_qos())
latched.publish(String(data="order 7: done"))  # once: only transient local can deliver it later
clouds = node.create_publisher(PointCloud2, NAMESPACE + "/cloud", sensor_data_qos())
rng = np.random.default_rng(0)
xyz = rng.uniform(-0.2, 0.2, (100, 3)).astype(np.float32)
cloud = cloud_to_msg(xyz, rng.integers(0, 256, (100, 3), dtype=np.uint8))
node.create_timer(0.1, lambda: clouds.publish(cloud))
print("ready", flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


def _env() -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def _pack_topic(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(PACK_TOPIC), *args], env=_env(), capture_output=True, text=True, timeout=RUN_TIMEOUT_S
    )


@pytest.fixture(scope="module")
def publisher() -> Iterator[None]:
    if not PACK_TOPIC.is_file():
        pytest.fail(f"{PACK_TOPIC} is missing: pip install --no-deps -e packages/pack_msgs_py")
    proc = subprocess.Popen(
        [sys.executable, "-c", f"NAMESPACE = {NAMESPACE!r}\n" + PUBLISHER],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        if not ready or proc.stdout.readline().strip() != "ready":
            proc.kill()
            pytest.fail(f"the publisher did not start: {proc.communicate(timeout=10)}")
        yield
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.mark.dds
def test_echo_once_prints_a_latched_string_published_before_it_started(publisher: None) -> None:
    res = _pack_topic("echo", f"{NAMESPACE}/latched", "--once", "--timeout", DISCOVERY_S)  # relative
    assert res.returncode == 0, res.stderr
    assert res.stdout == "data: 'order 7: done'\n---\n"


@pytest.mark.dds
def test_echo_resolves_a_relative_topic_in_the_namespace_given_after_ros_args(publisher: None) -> None:
    res = _pack_topic(
        "echo", "latched", "--once", "--timeout", DISCOVERY_S, "--ros-args", "-r", f"__ns:=/{NAMESPACE}"
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout == "data: 'order 7: done'\n---\n"


@pytest.mark.dds
def test_echo_count_prints_clouds_summarised(publisher: None) -> None:
    res = _pack_topic("echo", CLOUD_TOPIC, "--count", "2", "--timeout", DISCOVERY_S)
    assert res.returncode == 0, res.stderr
    messages = res.stdout.split("---\n")
    assert len(messages) == 3 and messages[2] == "", res.stdout
    for text in messages[:2]:
        assert "  frame_id: box\n" in text
        assert "\nwidth: 100\n" in text and "\npoint_step: 16\n" in text
        assert "\ndata: <1600 bytes>\nis_dense: true\n" in text


@pytest.mark.dds
def test_hz_reports_about_ten_hertz_and_exits_after_its_duration(publisher: None) -> None:
    started = time.monotonic()
    res = _pack_topic("hz", CLOUD_TOPIC, "--duration", "3", "--timeout", DISCOVERY_S)
    assert res.returncode == 0, res.stderr
    rates = [float(r) for r in re.findall(r"^average rate: ([0-9.]+)$", res.stdout, re.MULTILINE)]
    assert rates, res.stdout + res.stderr
    assert 5.0 < rates[-1] < 15.0, res.stdout
    assert re.search(r"\tmin: [0-9.]+s max: [0-9.]+s std dev: [0-9.]+s window: \d+", res.stdout)
    assert time.monotonic() - started < 20.0


def _list_until(expected: set[str], *args: str) -> list[str]:
    """The lines of ``pack_topic list ARGS``, tried up to three times until they hold ``expected``
    (discovery on a loaded machine can outlast one spin time)."""
    for _ in range(3):
        res = _pack_topic("list", *args, "--spin-time", "3")
        assert res.returncode == 0, res.stderr
        lines = res.stdout.splitlines()
        if expected <= set(lines):
            break
    return lines


@pytest.mark.dds
def test_list_with_types_shows_both_topics(publisher: None) -> None:
    expected = {f"{LATCHED_TOPIC} [std_msgs/msg/String]", f"{CLOUD_TOPIC} [sensor_msgs/msg/PointCloud2]"}
    lines = _list_until(expected, "-t")
    assert expected <= set(lines), lines
    assert lines == sorted(lines)
    plain = _list_until({LATCHED_TOPIC, CLOUD_TOPIC})
    assert {LATCHED_TOPIC, CLOUD_TOPIC} <= set(plain) and not any("[" in line for line in plain), plain


@pytest.mark.dds
def test_info_shows_the_publisher_and_its_qos(publisher: None) -> None:
    res = _pack_topic("info", f"{NAMESPACE}/latched", "--timeout", DISCOVERY_S)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "Type: std_msgs/msg/String"
    assert "Publisher count: 1" in lines and "Subscription count: 0" in lines
    assert any(line.endswith("reliability RELIABLE, durability TRANSIENT_LOCAL") for line in lines), lines


@pytest.mark.dds
def test_echo_of_a_missing_topic_exits_1_naming_it(publisher: None) -> None:
    res = _pack_topic("echo", f"{NAMESPACE}/missing", "--timeout", "1")
    assert res.returncode == 1
    assert f"'/{NAMESPACE}/missing'" in res.stderr and "Traceback" not in res.stderr
    assert res.stdout == ""


@pytest.mark.dds
def test_echo_of_a_type_whose_package_is_not_importable_exits_1_naming_it(publisher: None) -> None:
    """The publisher's sensor_msgs is hidden from the echoing process, as if it were not installed."""
    hide_sensor_msgs = (
        "import sys\n"
        "class Hide:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] == 'sensor_msgs':\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Hide())\n"
        "from pack_msgs_py.topic_tool import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", hide_sensor_msgs, "echo", CLOUD_TOPIC, "--once", "--timeout", DISCOVERY_S],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert "'sensor_msgs/msg/PointCloud2'" in res.stderr and "package 'sensor_msgs'" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.dds
def test_ctrl_c_ends_echo_with_status_0_and_no_traceback(publisher: None) -> None:
    proc = subprocess.Popen(
        [str(PACK_TOPIC), "echo", CLOUD_TOPIC, "--timeout", DISCOVERY_S],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30.0
        line = ""
        while line != "---\n" and time.monotonic() < deadline:  # a message has been printed
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                if not line:
                    break
        assert line == "---\n", "no message echoed within 30 s"
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
