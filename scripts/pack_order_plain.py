"""Send an order to a running cell with nothing but rclpy, pack_interfaces and the standard messages.

What an integrator's own client looks like (the project's ``pack_order`` does the same with more
care); the tests run it against a cell in other processes. One JSON line per feedback and one
for the result on stdout:

    python scripts/pack_order_plain.py apple lemon sugar_box --order-id o1 [--cancel-after 1]

``--cancel-after N`` cancels the goal once N items have landed (the cell stops before the next).
"""

from __future__ import annotations

import argparse
import json
import sys

import rclpy
from action_msgs.msg import GoalStatus
from pack_interfaces.action import PackOrder
from rclpy.action import ActionClient


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("items", nargs="+")
    parser.add_argument("--order-id", default="")
    parser.add_argument("--cancel-after", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=600.0)
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("plain_order_client")
    client = ActionClient(node, PackOrder, "pack/packer/pack_order")
    if not client.wait_for_server(timeout_sec=120.0):
        print(json.dumps({"error": "no PackOrder server"}), flush=True)
        return 3
    landed = 0
    goal_handle = None

    def on_feedback(msg: PackOrder.Impl.FeedbackMessage) -> None:
        nonlocal landed
        fb = msg.feedback
        landed += 1
        print(
            json.dumps(
                {"feedback": fb.item.item, "placed": fb.item.placed, "done": fb.done, "total": fb.total}
            )
        )
        sys.stdout.flush()
        if args.cancel_after and landed == args.cancel_after and goal_handle is not None:
            goal_handle.cancel_goal_async()

    goal = PackOrder.Goal(items=args.items, order_id=args.order_id)
    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    rclpy.spin_until_future_complete(node, sent, timeout_sec=60.0)
    goal_handle = sent.result()
    if goal_handle is None or not goal_handle.accepted:
        print(json.dumps({"error": "goal rejected"}), flush=True)
        return 1
    answer = goal_handle.get_result_async()
    rclpy.spin_until_future_complete(node, answer, timeout_sec=args.timeout)
    if not answer.done():
        print(json.dumps({"error": "no result in time"}), flush=True)
        return 1
    result = answer.result().result.result
    status = {GoalStatus.STATUS_SUCCEEDED: "succeeded", GoalStatus.STATUS_CANCELED: "canceled"}
    print(
        json.dumps(
            {
                "status": status.get(answer.result().status, "aborted"),
                "completed": result.completed,
                "cancelled": result.cancelled,
                "placed": [i.item for i in result.items if i.placed],
                "report_dir": result.report_dir,
                "error": result.error,
            }
        ),
        flush=True,
    )
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
