"""Enable a CiA 402 drive in profile velocity mode with python-canopen, as a user would.

A second, independent master for the vcan suite: python-canopen's BaseNode402 reads the
drive's PDO configuration over SDO, runs the CiA 402 state machine to operation enabled,
sets the target velocity (0x60FF) by SDO, holds it, then disables the drive. SYNC is produced
here so that the drive's synchronous TPDOs (the statusword) come. The verdict is the test's,
read off the candump log; this script prints what it saw, one JSON object per line.
"""

import argparse
import json
import sys
import time

STARTED = time.monotonic()

import canopen  # noqa: E402  (imported after the clock: importing is slow in an emulated VM)
from canopen.profiles.p402 import BaseNode402  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--iface", default="vcan0")
    parser.add_argument("--node", type=int, default=1)
    parser.add_argument("--eds", required=True)
    parser.add_argument("--velocity", type=int, required=True, help="target, drive units")
    parser.add_argument("--hold", type=float, default=1.0, help="seconds at the target")
    parser.add_argument("--sync-period", type=float, default=0.01)
    args = parser.parse_args()

    network = canopen.Network()
    network.connect(interface="socketcan", channel=args.iface)
    node = BaseNode402(args.node, args.eds)
    network.add_node(node)
    # Under a software-emulated VM this interpreter runs many times slower than on hardware:
    # answers that take microseconds there can take python-canopen's default 0.3 s to notice.
    node.sdo.RESPONSE_TIMEOUT = 5.0
    node.TIMEOUT_SWITCH_OP_MODE = 5.0
    node.TIMEOUT_SWITCH_STATE_FINAL = 5.0
    node.TIMEOUT_SWITCH_STATE_SINGLE = 2.0
    node.TIMEOUT_CHECK_TPDO = 1.0
    print(json.dumps({"ready_after_s": round(time.monotonic() - STARTED, 3)}), flush=True)
    try:
        node.nmt.state = "PRE-OPERATIONAL"
        node.setup_402_state_machine()
        network.sync.start(args.sync_period)
        node.nmt.state = "OPERATIONAL"
        time.sleep(0.1)
        node.op_mode = "PROFILED VELOCITY"
        print(json.dumps({"op_mode": node.op_mode}), flush=True)
        node.state = "OPERATION ENABLED"
        print(json.dumps({"state": node.state}), flush=True)
        node.sdo[0x60FF].raw = args.velocity
        end = time.monotonic() + args.hold
        while time.monotonic() < end:
            time.sleep(0.1)
            print(json.dumps({"velocity_actual": node.tpdo_values.get(0x606C),
                              "state": node.state}), flush=True)
        node.state = "SWITCH ON DISABLED"
        print(json.dumps({"state": node.state}), flush=True)
    finally:
        network.sync.stop()
        network.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
