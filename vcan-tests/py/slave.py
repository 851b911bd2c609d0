"""Stand on the bus as a CANopen slave that python-canopen implements, for the rig's master.

A python-canopen `LocalNode` built from one of the project's device descriptions, with a
device name, hardware and software version longer than an expedited SDO carries: whoever
reads them must use segmented transfers against a server the project did not write. It boots
(boot-up message), enters pre-operational with its heartbeat and answers SDO until killed.
"""

import argparse
import sys
import time

STARTED = time.monotonic()

import canopen  # noqa: E402  (imported after the clock: importing is slow in an emulated VM)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--iface", default="vcan0")
    parser.add_argument("--node", type=int, required=True)
    parser.add_argument("--eds", required=True)
    parser.add_argument("--name", required=True, help="0x1008, manufacturer device name")
    parser.add_argument("--heartbeat-ms", type=int, default=100)
    args = parser.parse_args()

    network = canopen.Network()
    network.connect(interface="socketcan", channel=args.iface)
    try:
        node = network.create_node(args.node, args.eds)
        node.sdo[0x1008].raw = args.name
        node.sdo[0x1009].raw = "python-canopen hardware " + canopen.__version__
        node.sdo[0x100A].raw = "python-canopen software " + canopen.__version__
        node.sdo[0x1017].raw = args.heartbeat_ms
        node.nmt.send_command(0x82)  # reset communication: the boot-up message
        node.nmt.send_command(0x80)  # pre-operational: the heartbeat starts
        print(f"ready after {time.monotonic() - STARTED:.3f} s", flush=True)
        while True:
            time.sleep(1.0)
    finally:
        network.disconnect()


if __name__ == "__main__":
    sys.exit(main())
