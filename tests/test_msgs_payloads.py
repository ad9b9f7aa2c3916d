"""Versioned JSON payloads: round trips, and every failure class reported with its field path."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pack_msgs_py.payloads import (
    Order,
    Payload,
    PayloadError,
    PlacementCommand,
    PlacementResult,
    SceneItemState,
    SceneState,
    parse_payload,
    payload_types,
    spec,
)

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "packages" / "pack_msgs_py"


def _item(i: int) -> SceneItemState:
    return SceneItemState(
        name=f"item{i}",
        instance=f"item{i}_0",
        hard=i % 2 == 0,
        stackable=i % 3 == 0,
        position=(0.01 * i, -0.02 * i, 0.05),
        quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
        size=(0.1, 0.08, 0.05 + 0.01 * i),
    )


def _scene() -> SceneState:
    return SceneState(items=tuple(_item(i) for i in range(3)), seed=7, stamp=12.5)


def _result() -> PlacementResult:
    return PlacementResult(
        request_id="r1",
        item="milk",
        x=0.05,
        y=-0.02,
        yaw=1.5,
        stable=True,
        at_rest=True,
        inside_box=True,
        start_penetration=False,
        final_position=(0.051, -0.019, 0.1),
        final_quaternion_wxyz=(0.7, 0.0, 0.0, 0.7),
        drift_xy=0.0014,
        rotation_change_deg=0.3,
        support="floor",
    )


SAMPLES: list[Payload] = [
    Order(items=("apple", "milk", "eggs"), order_id="o-1"),
    _item(4),
    _scene(),
    SceneState(items=(), seed=None, stamp=0.0),
    PlacementCommand(item="milk", x=0.1, y=-0.05, yaw=0.5, request_id="r1"),
    _result(),
]


@pytest.mark.parametrize("payload", SAMPLES, ids=lambda p: type(p).__name__)
def test_json_round_trip(payload: Payload) -> None:
    text = payload.to_json()
    data = json.loads(text)
    assert data["type"] == payload.TYPE and data["version"] == 1
    assert type(payload).from_json(text) == payload
    assert parse_payload(text) == payload


def test_envelope_and_defaults() -> None:
    cmd = PlacementCommand.from_json(
        '{"type": "placement_command", "version": 1, "item": "tea", "x": 1, "y": 2}'
    )
    assert cmd == PlacementCommand(item="tea", x=1.0, y=2.0, yaw=0.0, request_id="")
    assert isinstance(cmd.x, float)
    assert json.loads(Order(items=("a",)).to_json()) == {
        "type": "order",
        "version": 1,
        "items": ["a"],
        "order_id": "",
        "retries": None,
        "verify": None,
    }


def test_python_construction_is_validated_and_normalised() -> None:
    order = Order(items=["apple"])  # type: ignore[arg-type]
    assert order.items == ("apple",) and hash(order) == hash(Order(items=("apple",)))
    with pytest.raises(PayloadError, match=r"^placement_command\.x: expected a finite number, got nan$"):
        PlacementCommand(item="a", x=float("nan"), y=0.0)
    with pytest.raises(PayloadError, match=r"^order\.items: expected at least 1 item\(s\), got 0$"):
        Order(items=())


def test_payloads_are_frozen() -> None:
    cmd = PlacementCommand(item="a", x=0.0, y=0.0)
    with pytest.raises(AttributeError):
        cmd.x = 1.0  # type: ignore[misc]


def _scene_dict() -> dict:
    return json.loads(_scene().to_json())


def _mutated(path: list, value: object) -> str:
    """The scene JSON with the value at ``path`` replaced (or deleted when value is DELETE)."""
    data = _scene_dict()
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return json.dumps(data)


DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (
            ["items", 2, "position"],
            [0.1, 0.2],
            r"^scene_state\.items\[2\]\.position: expected 3 finite numbers, got 2$",
        ),
        (
            ["items", 1, "position", 1],
            float("nan"),
            r"^scene_state\.items\[1\]\.position\[1\]: expected a finite number, got nan$",
        ),
        (
            ["items", 0, "size", 2],
            float("inf"),
            r"^scene_state\.items\[0\]\.size\[2\]: expected a finite number, got inf$",
        ),
        (
            ["items", 0, "quaternion_wxyz"],
            [1, 0, 0],
            r"^scene_state\.items\[0\]\.quaternion_wxyz: expected 4 finite numbers, got 3$",
        ),
        (
            ["items", 0, "position"],
            "0,0,0",
            r"^scene_state\.items\[0\]\.position: expected 3 finite numbers, got string '0,0,0'$",
        ),
        (["items", 1, "hard"], 1, r"^scene_state\.items\[1\]\.hard: expected true or false, got 1$"),
        (["items", 2, "name"], "", r"^scene_state\.items\[2\]\.name: expected a non-empty string$"),
        (["items", 2, "instance"], 5, r"^scene_state\.items\[2\]\.instance: expected a string, got 5$"),
        (["items", 1, "stackable"], DELETE, r"^scene_state\.items\[1\]\.stackable: missing field$"),
        (["items", 1, "colour"], "red", r"^scene_state\.items\[1\]: unknown field 'colour'$"),
        (["items", 1, "x" * 1_000_000], 1, r"^scene_state\.items\[1\]: unknown field 'x{37}\.\.\.'$"),
        (["items", 0], [1, 2], r"^scene_state\.items\[0\]: expected an object, got list of 2$"),
        (["items"], {"a": 1}, r"^scene_state\.items: expected a list, got object$"),
        (["seed"], 1.5, r"^scene_state\.seed: expected an integer, got 1\.5$"),
        (["seed"], True, r"^scene_state\.seed: expected an integer, got true$"),
        (["stamp"], "now", r"^scene_state\.stamp: expected a finite number, got string 'now'$"),
        (["stamp"], DELETE, r"^scene_state\.stamp: missing field$"),
        (["type"], "order", r"^scene_state\.type: expected 'scene_state', got string 'order'$"),
        (["type"], DELETE, r"^scene_state\.type: missing field$"),
        (["version"], 2, r"^scene_state\.version: unsupported version 2 \(supported: 1\)$"),
        (["version"], "1", r"^scene_state\.version: expected an integer, got string '1'$"),
        (["version"], DELETE, r"^scene_state\.version: missing field$"),
    ],
)
def test_scene_state_errors_name_the_field_path(path: list, value: object, message: str) -> None:
    with pytest.raises(PayloadError, match=message):
        SceneState.from_json(_mutated(path, value))


def test_seed_may_be_null() -> None:
    assert SceneState.from_json(_mutated(["seed"], None)).seed is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"type": "order", "version": 1, "items": ["a"', r"^order: malformed JSON: "),
        (b"\xff\xfe{", r"^order: malformed JSON: "),
        ("[1, 2]", r"^order: expected a JSON object, got list of 2$"),
        ('"order"', r"^order: expected a JSON object, got string 'order'$"),
        (
            '{"type": "order", "version": 1, "items": []}',
            r"^order\.items: expected at least 1 item\(s\), got 0$",
        ),
        (
            '{"type": "order", "version": 1, "items": ["a", ""]}',
            r"^order\.items\[1\]: expected a non-empty string$",
        ),
        (
            '{"type": "order", "version": 1, "items": ["a", 3]}',
            r"^order\.items\[1\]: expected a string, got 3$",
        ),
        (
            '{"type": "order", "version": 1, "items": "apple"}',
            r"^order\.items: expected a list, got string 'apple'$",
        ),
        (
            '{"type": "order", "version": 1, "items": ["a"], "order_id": null}',
            r"^order\.order_id: expected a string, got null$",
        ),
    ],
)
def test_order_errors(text: str | bytes, message: str) -> None:
    with pytest.raises(PayloadError, match=message):
        Order.from_json(text)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"x": "0.1"}, r"^placement_command\.x: expected a finite number, got string '0\.1'$"),
        ({"x": True}, r"^placement_command\.x: expected a finite number, got true$"),
        ({"y": 1e400}, r"^placement_command\.y: expected a finite number, got inf$"),
        ({"yaw": 10**400}, r"^placement_command\.yaw: expected a finite number, got 1000"),
        ({"item": ""}, r"^placement_command\.item: expected a non-empty string$"),
    ],
)
def test_placement_command_errors(fields: dict, message: str) -> None:
    data = {"type": "placement_command", "version": 1, "item": "milk", "x": 0.0, "y": 0.0, **fields}
    with pytest.raises(PayloadError, match=message):
        PlacementCommand.from_json(json.dumps(data))


def test_nan_literal_in_json_is_rejected_with_path() -> None:
    text = _result().to_json().replace('"drift_xy": 0.0014', '"drift_xy": NaN')
    with pytest.raises(
        PayloadError, match=r"^placement_result\.drift_xy: expected a finite number, got nan$"
    ):
        PlacementResult.from_json(text)


def test_placement_result_bad_final_pose() -> None:
    data = json.loads(_result().to_json())
    data["final_quaternion_wxyz"] = [1, 0, 0, 0, 0]
    with pytest.raises(
        PayloadError, match=r"^placement_result\.final_quaternion_wxyz: expected 4 finite numbers, got 5$"
    ):
        PlacementResult.from_json(json.dumps(data))


def test_parse_payload_rejects_unknown_type() -> None:
    with pytest.raises(PayloadError, match=r"^payload\.type: unknown payload type string 'pizza'"):
        parse_payload('{"type": "pizza", "version": 1}')
    with pytest.raises(PayloadError, match=r"^payload: malformed JSON"):
        parse_payload("{")


def test_new_payloads_take_a_few_lines() -> None:
    class Ping(Payload, name="test_ping_payload"):
        sender: str = spec(non_empty=True)
        pose: tuple[float, float] = (0.0, 0.0)
        tags: tuple[str, ...] = ()
        retries: int | None = None

    assert payload_types()["test_ping_payload"] is Ping
    ping = Ping(sender="me", pose=(1, 2), tags=("a",))
    assert Ping.from_json(ping.to_json()) == ping
    with pytest.raises(
        PayloadError, match=r"^test_ping_payload\.pose\[0\]: expected a finite number, got string 'a'$"
    ):
        Ping.from_json('{"type": "test_ping_payload", "version": 1, "sender": "me", "pose": ["a", 1]}')
    with pytest.raises(ValueError, match="already defined"):

        class Duplicate(Payload, name="order"):
            x: int


def test_payloads_and_codecs_import_without_ros() -> None:
    """Tools without a ROS install (offline scripts, notebooks) can use the pure parts."""
    code = (
        "import sys\n"
        "for m in ('rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'builtin_interfaces'):\n"
        "    sys.modules[m] = None\n"
        "import numpy as np\n"
        "import pack_msgs_py\n"
        "from pack_msgs_py.payloads import Order\n"
        "from pack_msgs_py.pointcloud2 import encode_cloud, decode_cloud\n"
        "assert Order.from_json(Order(items=('a',)).to_json()).items == ('a',)\n"
        "xyz = np.ones((4, 3), np.float32)\n"
        "f, step, data = encode_cloud(xyz)\n"
        "assert (decode_cloud(f, step, step * 4, 1, 4, False, data).xyz == xyz).all()\n"
        "assert abs(pack_msgs_py.quaternion_to_yaw(pack_msgs_py.yaw_to_quaternion(0.5)) - 0.5) < 1e-12\n"
        "print('ok')\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PYTHONPATH": str(PACKAGE_ROOT), "PATH": "/usr/bin:/bin"},
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
