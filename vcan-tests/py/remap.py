"""Remap the rig's PDOs to another layout with python-canopen, as a vendor tool would.

The drive gets a vendor-typical layout (controlword alone in its one RPDO, asynchronous;
statusword alone in TPDO1 on change, position and velocity actual in TPDO2 on a 20 ms timer);
each encoder sends its position on a 50 ms event timer instead of on SYNC. python-canopen's
PDO `save()` writes each PDO over SDO in its own order. A master that configures its nodes at
boot must put its catalogue back.
"""

import argparse
import sys
import time

STARTED = time.monotonic()

import canopen  # noqa: E402  (imported after the clock: importing is slow in an emulated VM)


def remap_drive(node: canopen.RemoteNode) -> None:
    node.rpdo.read()
    node.tpdo.read()
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(0x6040)
    node.rpdo[1].trans_type = 255
    node.rpdo[1].enabled = True
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6041)
    node.tpdo[1].trans_type = 255
    node.tpdo[1].enabled = True
    node.tpdo[2].clear()
    node.tpdo[2].add_variable(0x6064)
    node.tpdo[2].add_variable(0x606C)
    node.tpdo[2].trans_type = 254
    node.tpdo[2].event_timer = 20
    node.tpdo[2].enabled = True
    node.rpdo.save()
    node.tpdo.save()


def remap_encoder(node: canopen.RemoteNode) -> None:
    node.tpdo.read()
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6004)
    node.tpdo[1].trans_type = 254
    node.tpdo[1].event_timer = 50
    node.tpdo[1].enabled = True
    node.tpdo.save()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--iface", default="vcan0")
    parser.add_argument("--drive", nargs=2, metavar=("NODE", "EDS"), required=True)
    parser.add_argument("--encoder", nargs=2, metavar=("NODE", "EDS"), action="append",
                        default=[])
    args = parser.parse_args()
    network = canopen.Network()
    network.connect(interface="socketcan", channel=args.iface)
    print(f"ready after {time.monotonic() - STARTED:.3f} s", flush=True)
    try:
        drive = network.add_node(int(args.drive[0]), args.drive[1])
        # A software-emulated VM runs this interpreter many times slower than hardware would.
        drive.sdo.RESPONSE_TIMEOUT = 5.0
        remap_drive(drive)
        print(f"drive {drive.id}: remapped", flush=True)
        for node_id, eds in args.encoder:
            encoder = network.add_node(int(node_id), eds)
            encoder.sdo.RESPONSE_TIMEOUT = 5.0
            remap_encoder(encoder)
            print(f"encoder {encoder.id}: remapped", flush=True)
    finally:
        network.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
