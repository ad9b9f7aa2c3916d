"""pack_order: send an order to a running cell and watch it pack (the PackOrder action's client).

    pack_order apple lemon sugar_box --order-id o1 [--retries 0] [--no-verify] [--namespace cell_a]

One line per item as it lands (the action's feedback), then the order's summary. Ctrl-C cancels
the order: the cell stops before its next item, keeps what it packed, and the summary says so.
Exit status: 0 every item placed, 1 not (refused, aborted, an item not placed), 2 no cell answered,
130 cancelled. The same goal from a machine with ROS 2 installed:

    ros2 action send_goal /pack/packer/pack_order pack_interfaces/action/PackOrder \\
        "{items: [apple, lemon], order_id: o1}" --feedback
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

from pack_cell.order_report import describe_item
from pack_msgs_py import PACK_ORDER_ACTION
from pack_msgs_py.payloads import Order, OrderResult, PackedItem, PayloadError
from pack_msgs_py.typed_msgs import from_msg, to_msg

EXIT_DONE, EXIT_INCOMPLETE, EXIT_NO_CELL, EXIT_CANCELLED = 0, 1, 2, 130


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="pack_order", description="Send an order to a running packing cell (PackOrder action)."
    )
    parser.add_argument("items", nargs="+", help="catalogue names, in the order they arrive")
    parser.add_argument("--order-id", default="", help="names the report folder; resend it to resume")
    parser.add_argument("--retries", type=int, default=None, help="candidates after an unstable drop")
    verify = parser.add_mutually_exclusive_group()
    verify.add_argument(
        "--verify", dest="verify", action="store_true", default=None, help="check in the twin"
    )
    verify.add_argument("--no-verify", dest="verify", action="store_false", help="algorithm 1 alone")
    parser.add_argument("--namespace", default="", help="the cell's namespace (pack_cell --namespace)")
    parser.add_argument("--wait", type=float, default=30.0, help="seconds to wait for a cell (default 30)")
    return parser.parse_args(argv)


def summary(result: OrderResult) -> str:
    placed = sum(i.placed for i in result.items)
    how = "cancelled" if result.cancelled else ("completed" if result.completed else "not completed")
    line = f"order {result.order_id!r} {how}: {placed}/{len(result.items)} placed in {result.seconds:.1f} s"
    if result.error:
        line += f" ({result.error})"
    return line + (f"\nreport: {result.report_dir}/report.md" if result.report_dir else "")


def main(argv: Sequence[str] | None = None) -> int:
    import rclpy
    from pack_interfaces.action import PackOrder
    from rclpy.action import ActionClient

    ros_args = list(sys.argv[1:] if argv is None else argv)
    own = ros_args[: ros_args.index("--ros-args")] if "--ros-args" in ros_args else ros_args
    args = parse_args(own)
    try:
        order = Order(
            items=tuple(args.items), order_id=args.order_id, retries=args.retries, verify=args.verify
        )
    except PayloadError as exc:
        print(f"pack_order: {exc}", file=sys.stderr)
        return EXIT_INCOMPLETE
    rclpy.init(
        args=["pack_order", *ros_args[len(own) :]], signal_handler_options=rclpy.SignalHandlerOptions.NO
    )
    node = rclpy.create_node("pack_order", namespace=args.namespace or None)
    name = PACK_ORDER_ACTION
    client = ActionClient(node, PackOrder, name)
    interrupted = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    try:
        if not client.wait_for_server(timeout_sec=args.wait):
            print(f"pack_order: no cell serves {node.resolve_topic_name(name)} (is pack_cell running?)")
            return EXIT_NO_CELL

        def on_feedback(msg: PackOrder.Impl.FeedbackMessage) -> None:
            fb = msg.feedback
            print(f"[{fb.done}/{fb.total}] {describe_item(from_msg(fb.item, PackedItem))}", flush=True)

        sent = client.send_goal_async(to_msg(order), feedback_callback=on_feedback)
        while not sent.done():
            rclpy.spin_once(node, timeout_sec=0.1)
        handle = sent.result()
        if not handle.accepted:
            print("pack_order: the cell rejected the order")
            return EXIT_INCOMPLETE
        print(f"order sent: {', '.join(order.items)} (Ctrl-C cancels)", flush=True)
        answer = handle.get_result_async()
        cancelling = False
        while not answer.done():
            if interrupted.is_set() and not cancelling:
                cancelling = True
                print("cancelling: the cell stops before the next item", flush=True)
                handle.cancel_goal_async()
            rclpy.spin_once(node, timeout_sec=0.1)
        result = from_msg(answer.result().result.result, OrderResult)
        print(summary(result), flush=True)
        if result.cancelled:
            return EXIT_CANCELLED
        return EXIT_DONE if result.completed else EXIT_INCOMPLETE
    finally:
        client.destroy()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
