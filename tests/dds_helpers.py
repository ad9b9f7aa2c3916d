"""A private rclpy participant for tests: its own Context, executor and nodes.

Two of them in one test process are two DDS participants, so samples between them go through
discovery, serialization and the transport rather than an in-process shortcut.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

DEADLINE_S = 10.0


class Participant:
    """One private rclpy Context with its executor and nodes."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []

    def node(self, name: str) -> Node:
        node = rclpy.create_node(name, context=self.context)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(
        self, done: Callable[[], bool], timeout_s: float = DEADLINE_S, each: Callable[[], Any] | None = None
    ) -> bool:
        """Spin until ``done()`` or the deadline; ``each`` runs between spins (e.g. a re-publish)."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                return False
            if each is not None:
                each()
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def close(self) -> None:
        # The executor first: after spin_once its wait set still holds the nodes' handles, and
        # destroy_node would wait for them forever (rclpy's destroy_when_not_in_use).
        self.executor.shutdown(timeout_sec=5.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.shutdown(context=self.context)
