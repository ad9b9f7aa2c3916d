"""Typed, versioned payloads: the cell's data model, free of ROS, and its JSON form.

Orders, scene states, placement commands and results are frozen dataclasses the core, the journals,
the reports and the tests use; on the wire they travel as pack_interfaces messages
(``typed_msgs`` converts both ways), in files as JSON. Every payload's JSON form is
``{"type": "<name>", "version": <n>, ...fields}``. Decoding validates everything and raises
``PayloadError`` naming the offending field path (``scene_state.items[2].position: ...``), so a
bad message from another node is rejected with a reason instead of crashing a callback.

Validation is generic: it is derived from each dataclass's type hints, with a few constraints
given through ``spec(...)``. Supported field types: str, bool, int, float (finite), X | None,
tuple[X, ...], fixed tuple[X, Y, ...] and nested Payload classes. A new payload is a few lines::

    class Ping(Payload, name="ping"):
        sender: str = spec(non_empty=True)
        delay: float = 0.0

This module imports no ROS package.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Callable
from typing import Any, ClassVar, Self, TypeVar, Union, dataclass_transform

__all__ = [
    "AffordancePrediction",
    "ItemRequest",
    "Order",
    "OrderResult",
    "PackedItem",
    "Payload",
    "PayloadError",
    "PlacementCandidate",
    "PlacementCommand",
    "PlacementResult",
    "ResetRequest",
    "SceneItemState",
    "SceneState",
    "parse_payload",
    "payload_types",
    "spec",
]

P = TypeVar("P", bound="Payload")
Converter = Callable[[Any, str], Any]


class PayloadError(ValueError):
    """A payload failed validation; the message starts with the offending field path."""


def spec(default: Any = dataclasses.MISSING, *, non_empty: bool = False, min_items: int = 0) -> Any:
    """Declare a payload field with constraints the type hint cannot express.

    ``non_empty``: strings (or the strings inside a tuple) must not be empty.
    ``min_items``: a variable-length tuple needs at least this many items.
    """
    metadata = {"non_empty": non_empty, "min_items": min_items}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


# --- converters: JSON value (or Python value) -> validated, normalised field value ------------


def _describe(value: Any) -> str:
    """Short JSON-flavoured description of a bad value for error messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        text = repr(value)
        return text if len(text) <= 40 else text[:37] + "..."
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"string {text!r}"
    if isinstance(value, (list, tuple)):
        return f"list of {len(value)}"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _str_converter(non_empty: bool) -> Converter:
    def convert(value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise PayloadError(f"{path}: expected a string, got {_describe(value)}")
        if non_empty and not value:
            raise PayloadError(f"{path}: expected a non-empty string")
        return value

    return convert


def _bool(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise PayloadError(f"{path}: expected true or false, got {_describe(value)}")
    return value


def _int(value: Any, path: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise PayloadError(f"{path}: expected an integer, got {_describe(value)}")
    return int(value)


def _float(value: Any, path: str) -> float:
    if _is_number(value):
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if math.isfinite(number):
            return number
    raise PayloadError(f"{path}: expected a finite number, got {_describe(value)}")


def _optional(inner: Converter) -> Converter:
    def convert(value: Any, path: str) -> Any:
        return None if value is None else inner(value, path)

    return convert


def _var_tuple(inner: Converter, min_items: int) -> Converter:
    def convert(value: Any, path: str) -> tuple[Any, ...]:
        if not isinstance(value, (list, tuple)):
            raise PayloadError(f"{path}: expected a list, got {_describe(value)}")
        if len(value) < min_items:
            raise PayloadError(f"{path}: expected at least {min_items} item(s), got {len(value)}")
        return tuple(inner(v, f"{path}[{i}]") for i, v in enumerate(value))

    return convert


def _fixed_tuple(inners: list[Converter], all_floats: bool) -> Converter:
    n = len(inners)
    what = f"{n} finite numbers" if all_floats else f"a list of {n} items"

    def convert(value: Any, path: str) -> tuple[Any, ...]:
        if not isinstance(value, (list, tuple)):
            raise PayloadError(f"{path}: expected {what}, got {_describe(value)}")
        if len(value) != n:
            raise PayloadError(f"{path}: expected {what}, got {len(value)}")
        return tuple(conv(v, f"{path}[{i}]") for i, (conv, v) in enumerate(zip(inners, value)))

    return convert


def _nested(cls: type[Payload]) -> Converter:
    def convert(value: Any, path: str) -> Payload:
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            raise PayloadError(f"{path}: expected an object, got {_describe(value)}")
        return cls._from_fields(value, path)

    return convert


def _make_converter(tp: Any, meta: typing.Mapping[str, Any]) -> Converter:
    """Turn a type hint into a converter; unsupported hints fail when the class is first used."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is str:
        return _str_converter(bool(meta.get("non_empty")))
    if tp is bool:
        return _bool
    if tp is int:
        return _int
    if tp is float:
        return _float
    if origin in (Union, types.UnionType) and type(None) in args:
        others = [a for a in args if a is not type(None)]
        if len(others) == 1:
            return _optional(_make_converter(others[0], meta))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _var_tuple(_make_converter(args[0], meta), int(meta.get("min_items", 0)))
        if args and Ellipsis not in args:
            return _fixed_tuple([_make_converter(a, meta) for a in args], all(a is float for a in args))
    if isinstance(tp, type) and issubclass(tp, Payload):
        return _nested(tp)
    raise TypeError(f"unsupported payload field type {tp!r}")


_CONVERTERS: dict[type, list[tuple[dataclasses.Field[Any], Converter]]] = {}


def _converters(cls: type[Payload]) -> list[tuple[dataclasses.Field[Any], Converter]]:
    """Per-class converters, built on first use (so hints may name classes defined later)."""
    found = _CONVERTERS.get(cls)
    if found is None:
        hints = typing.get_type_hints(cls)
        found = [(f, _make_converter(hints[f.name], f.metadata)) for f in dataclasses.fields(cls)]
        _CONVERTERS[cls] = found
    return found


def _to_jsonable(value: Any) -> Any:
    if isinstance(value, Payload):
        return value.to_dict()
    if isinstance(value, tuple):
        return [_to_jsonable(v) for v in value]
    return value


# --- the base class ----------------------------------------------------------------------------

_REGISTRY: dict[str, type[Payload]] = {}


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, spec))
class Payload:
    """Base of all payloads: subclassing with ``name=...`` makes a validated frozen dataclass."""

    TYPE: ClassVar[str]
    VERSION: ClassVar[int]

    def __init_subclass__(cls, *, name: str, version: int = 1, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if name in _REGISTRY:
            raise ValueError(f"payload type {name!r} is already defined by {_REGISTRY[name].__qualname__}")
        dataclasses.dataclass(frozen=True)(cls)
        cls.TYPE = name
        cls.VERSION = version
        _REGISTRY[name] = cls

    def __post_init__(self) -> None:
        """Validate and normalise (lists -> tuples, ints -> floats) however the object was built."""
        for f, convert in _converters(type(self)):
            object.__setattr__(self, f.name, convert(getattr(self, f.name), f"{self.TYPE}.{f.name}"))

    # -- encoding --

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON-ready values, without the type/version envelope."""
        return {f.name: _to_jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def to_json(self) -> str:
        """``{"type": ..., "version": ..., ...fields}`` as a JSON string (never NaN/Infinity)."""
        return json.dumps({"type": self.TYPE, "version": self.VERSION, **self.to_dict()}, allow_nan=False)

    # -- decoding --

    @classmethod
    def _from_fields(cls, data: dict[str, Any], path: str) -> Self:
        names = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in names:
                name = key if len(key) <= 40 else key[:37] + "..."  # a 1 MB key is not echoed
                raise PayloadError(f"{path}: unknown field {name!r}")
        kwargs: dict[str, Any] = {}
        for f, convert in _converters(cls):
            if f.name in data:
                kwargs[f.name] = convert(data[f.name], f"{path}.{f.name}")
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise PayloadError(f"{path}.{f.name}: missing field")
        return cls(**kwargs)

    @classmethod
    def from_dict(cls, data: Any) -> Self:
        """Validate a decoded JSON object including its type/version envelope."""
        root = cls.TYPE
        if not isinstance(data, dict):
            raise PayloadError(f"{root}: expected a JSON object, got {_describe(data)}")
        body = dict(data)
        if "type" not in body:
            raise PayloadError(f"{root}.type: missing field")
        kind = body.pop("type")
        if kind != root:
            raise PayloadError(f"{root}.type: expected {root!r}, got {_describe(kind)}")
        if "version" not in body:
            raise PayloadError(f"{root}.version: missing field")
        version = _int(body.pop("version"), f"{root}.version")
        if version != cls.VERSION:
            raise PayloadError(f"{root}.version: unsupported version {version} (supported: {cls.VERSION})")
        return cls._from_fields(body, root)

    @classmethod
    def from_json(cls, text: str | bytes) -> Self:
        """Parse and validate; any problem raises PayloadError, never KeyError/TypeError."""
        return cls.from_dict(_loads(text, cls.TYPE))


def _loads(text: Any, root: str) -> Any:
    if not isinstance(text, (str, bytes, bytearray)):
        raise PayloadError(f"{root}: expected JSON text, got {type(text).__name__}")
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise PayloadError(f"{root}: malformed JSON: {exc}") from None


def payload_types() -> dict[str, type[Payload]]:
    """All registered payload classes by type name (a copy)."""
    return dict(_REGISTRY)


def parse_payload(text: str | bytes) -> Payload:
    """Decode a payload whose type is only known from its "type" field."""
    data = _loads(text, "payload")
    if not isinstance(data, dict):
        raise PayloadError(f"payload: expected a JSON object, got {_describe(data)}")
    kind = data.get("type")
    cls = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise PayloadError(
            f"payload.type: unknown payload type {_describe(kind)} (known: {sorted(_REGISTRY)})"
        )
    return cls.from_dict(data)


# --- the suite's payloads ----------------------------------------------------------------------


class Order(Payload, name="order"):
    """Grocery items to pack, by catalogue name, in the order they arrive."""

    items: tuple[str, ...] = spec(non_empty=True, min_items=1)
    order_id: str = ""
    retries: int | None = None
    """Further candidates after an unstable drop for this order (None: the packer's parameter)."""
    verify: bool | None = None
    """Check candidates in the twin for this order (None: as the packer started)."""


class SceneItemState(Payload, name="scene_item_state"):
    """Ground truth of one item in the simulated box (SAPIEN order: quaternion w, x, y, z)."""

    name: str = spec(non_empty=True)
    instance: str
    hard: bool
    stackable: bool
    position: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]
    size: tuple[float, float, float]


class SceneState(Payload, name="scene_state"):
    """Everything in the box at ``stamp`` (seconds); ``seed`` reproduces the simulation if set."""

    items: tuple[SceneItemState, ...]
    seed: int | None
    stamp: float
    generation: str = ""
    """Changes when the simulator restarts: a packer that sees a new generation mid-order knows
    the box is no longer the one it packed."""
    request_id: str = ""
    """The reset request this state answers ('' for any other change)."""
    error: str = ""
    """Why that reset was refused (the box is then unchanged); '' when it was done."""


class PlacementCommand(Payload, name="placement_command"):
    """Ask the simulator to drop ``item`` at (x, y) in the box frame, turned by ``yaw`` radians."""

    item: str = spec(non_empty=True)
    x: float
    y: float
    yaw: float = 0.0
    request_id: str = ""
    keep_if_unstable: bool = True
    """False: an unstable drop is taken out again (the box stays as it was), so the packer can
    retry elsewhere; True: the item stays where it came to rest if that is inside the box. An item
    that comes to rest outside the box (over a wall, on the ground, above the rim) is always taken
    out again: the box is a hard limit."""


class PlacementResult(Payload, name="placement_result"):
    """Outcome of a PlacementCommand: where the item came to rest and whether that is acceptable."""

    request_id: str
    item: str
    x: float
    y: float
    yaw: float
    stable: bool
    at_rest: bool
    inside_box: bool
    start_penetration: bool
    final_position: tuple[float, float, float]
    final_quaternion_wxyz: tuple[float, float, float, float]
    drift_xy: float
    rotation_change_deg: float
    support: str
    error: str = ""
    kept: bool = True
    """Whether the item stays in the box (False: an unstable drop taken out again, or an error)."""
    physics_s: float = 0.0
    """Wall time of the drop and settling simulation."""
    render_s: float = 0.0
    """Wall time of rendering and publishing the new scene cloud (0 when the box did not change)."""
    outside: str = ""
    """Why the rest position is not in the box (over a wall, on the ground, above the rim), in
    which case the item was taken out again; '' when it is in the box."""
    supports: tuple[str, ...] = ()
    """Every partner carrying part of the item's weight, most first ('floor', item instances)."""
    touching: tuple[str, ...] = ()
    """Every partner the item touches where it came to rest."""


class ItemRequest(Payload, name="item_request"):
    """Present ``item`` as the next one to place: the simulator answers with its complete cloud."""

    item: str = spec(non_empty=True)
    request_id: str = ""


class ResetRequest(Payload, name="reset_request"):
    """Rebuild the box: ``items`` placed as the scene generator would (None: sampled from the
    training pool; empty: an empty box), reproducibly from ``seed``."""

    seed: int = 0
    items: tuple[str, ...] | None = spec(default=(), non_empty=True)
    mode: str = "semantic"
    request_id: str = ""


class PlacementCandidate(Payload, name="placement_candidate"):
    """One scored placement: a scene point (box frame) and the yaw that scored it best."""

    x: float
    y: float
    z: float
    yaw: float
    score: float


class AffordancePrediction(Payload, name="affordance_prediction"):
    """What the affordance node concluded from one (scene, item) cloud pair, best candidate first.

    The two stamps (seconds) name the input clouds, so a consumer can tell a prediction for the
    current scene and item from one computed on an older pair.
    """

    scene_stamp: float
    item_stamp: float
    frame_id: str
    candidates: tuple[PlacementCandidate, ...] = spec(min_items=1)
    scene_points: int
    item_points: int
    checkpoint: str
    seconds: float


class PackedItem(Payload, name="packed_item"):
    """One item of an order as the packer placed it, judged (MS/MD: thesis eq. 3.1-3.2).

    ms / md are None ('n.a.') where the box held no item of that class; an item that could not be
    placed at all has ``error`` set and ``placed`` false.
    """

    order_id: str
    index: int
    item: str = spec(non_empty=True)
    hard: bool
    placed: bool
    x: float
    y: float
    z: float
    yaw: float
    score: float
    attempts: int
    stable: bool
    ms: float | None
    md: float | None
    ms_lt_md: bool | None
    plausible: bool
    clause: str
    final_position: tuple[float, float, float]
    present_s: float
    """Request to prediction, less the network's own time: item cloud, transport, queueing."""
    predict_s: float
    """The network's time on the pair (as the affordance node measured it)."""
    place_s: float
    """Drop and settling simulation, all attempts."""
    sense_s: float
    """Rendering and publishing the scene cloud after the placement."""
    total_s: float
    """Request to final result, all waits included."""
    error: str = ""
    checked: int = 0
    """Candidates the twin checked before the drop (0: verification off)."""
    chosen_rank: int = 0
    """The executed candidate's rank among those checked (1: the first checked; 0: verification off)."""
    rule_checked: int = 0
    """Of checked, the twin's own places (those its rule accepts), beside the network's."""
    chosen_from: str = ""
    """Where the executed candidate came from: "network", "rule" (the twin's), "" (verification off)."""
    twin_accepted: bool | None = None
    """The twin accepted the executed candidate (false: it accepted none, the best was taken)."""
    twin_clause: str = ""
    """The twin's deciding clause for the executed candidate."""
    verify_s: float = 0.0
    """Building the twin and checking, before the drop."""
    twin_build_s: float = 0.0
    """Of verify_s, building the twin (locating the box's items)."""


class OrderResult(Payload, name="order_result"):
    """A whole order: every item's result and where the report was written."""

    order_id: str
    items: tuple[PackedItem, ...]
    completed: bool
    report_dir: str
    seconds: float
    error: str = ""
    cancelled: bool = False
    """Its sender cancelled it between two items (the items packed until then are in ``items``)."""
