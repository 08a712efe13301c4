"""Container health checks for docker-compose.

    python deploy/healthcheck.py tcp 127.0.0.1:7447   # the router listens
    python deploy/healthcheck.py alive arm_control    # its liveliness token is seen

`alive` asks the router, as a Zenoh client, whether the token
`mobman/<robot>/alive/<service>` is declared: that is what the coordinator and
the controllers watch, so "healthy" here means the same as "alive" on the bus.
Exit 0 healthy, 1 unhealthy (docker's convention). Settings come from the
environment the service itself uses (MOBMAN_ROBOT, ZENOH_CONNECT, and
ZENOH_CONFIG as the bottom layer, so the TLS example's certificates apply).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys


def check_tcp(address: str, timeout_s: float) -> bool:
    """True when a TCP connection to HOST:PORT is accepted."""
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            return True
    except OSError:
        return False


def check_alive(service: str, robot: str, connect: list[str], config_file: str | None, timeout_s: float) -> bool:
    """True when the router knows the liveliness token of `service`."""
    import zenoh  # imported here: the tcp check must stay cheap

    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("scouting/multicast/enabled", "false")
    # a health check answers within its timeout; it never waits for the router forever
    config.insert_json5("connect/timeout_ms", str(int(timeout_s * 1000)))
    config.insert_json5("connect/exit_on_failure", "true")
    with zenoh.open(config) as session:
        replies = session.liveliness().get(f"mobman/{robot}/alive/{service}", timeout=timeout_s)
        return any(reply.ok is not None for reply in replies)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="check", required=True)
    tcp = sub.add_parser("tcp", help="a TCP port accepts connections")
    tcp.add_argument("address", help="HOST:PORT")
    alive = sub.add_parser("alive", help="a service's liveliness token is declared")
    alive.add_argument("service")
    parser.add_argument("--timeout", type=float, default=2.0, help="seconds (default 2)")
    args = parser.parse_args(argv)

    if args.check == "tcp":
        healthy = check_tcp(args.address, args.timeout)
    else:
        robot = os.environ.get("MOBMAN_ROBOT", "mm1")
        connect = [e for e in os.environ.get("ZENOH_CONNECT", "tcp/router:7447").split(",") if e]
        import zenoh

        try:
            healthy = check_alive(args.service, robot, connect, os.environ.get("ZENOH_CONFIG"), args.timeout)
        except zenoh.ZError as exc:  # no router, or a bad config file: unhealthy, and why
            print(f"healthcheck: {exc}", file=sys.stderr)
            healthy = False
    if not healthy:
        print(f"healthcheck: {args.check} {getattr(args, 'address', None) or args.service}: not healthy", file=sys.stderr)
    return 0 if healthy else 1


if __name__ == "__main__":
    sys.exit(main())
