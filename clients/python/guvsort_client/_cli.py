"""Command-line plumbing shared by ``replay`` and ``gate``: one set of transport options
and one way to open each port, so that both tools talk to the sorter the same way."""

from __future__ import annotations

import argparse
from typing import Any, Optional

from . import wire

DEFAULT_ZENOH_ENDPOINT = "tcp/127.0.0.1:7447"


def add_transport_args(p: argparse.ArgumentParser, flag: str) -> None:
    p.add_argument(flag, dest="transport", choices=["iceoryx2", "zenoh"], required=True,
                   help="iceoryx2: shared memory on this host; zenoh: TCP")
    p.add_argument("--instrument", default="default",
                   help="instrument id: services are <prefix>/<instrument>/... (default: %(default)s)")
    p.add_argument("--prefix", default=wire.DEFAULT_PREFIX, help="service prefix (default: %(default)s)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"zenoh: endpoint to connect to (repeatable; default {DEFAULT_ZENOH_ENDPOINT} "
                        "unless --listen is given)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh: endpoint to listen on instead (the sorter then connects)")


class Ports:
    """The transport-specific ports a tool needs, opened from parsed arguments."""

    def __init__(self, args: argparse.Namespace):
        self.transport = args.transport
        self.session: Optional[Any] = None
        if args.transport == "zenoh":
            from . import zen

            listen = args.listen or []
            connect = args.connect if args.connect is not None else ([] if listen else [DEFAULT_ZENOH_ENDPOINT])
            self.session = zen.Session(args.instrument, args.prefix, listen=listen, connect=connect)
            self._mod = zen
        else:
            from . import iox

            self._mod = iox
        self.instrument = args.instrument
        self.prefix = args.prefix

    def decisions(self):
        if self.transport == "zenoh":
            return self._mod.DecisionSubscriber(self.session)
        return self._mod.DecisionSubscriber(self.instrument, self.prefix)

    def reports(self):
        if self.transport == "zenoh":
            return self._mod.ReportSubscriber(self.session)
        return self._mod.ReportSubscriber(self.instrument, self.prefix)

    def statuses(self):
        """The sorter's answers to our MeasurementInfo (subscribe before publishing it)."""
        if self.transport == "zenoh":
            return self._mod.StatusSubscriber(self.session)
        return self._mod.StatusSubscriber(self.instrument, self.prefix)

    def events(self):
        if self.transport == "zenoh":
            return self._mod.EventPublisher(self.session)
        return self._mod.EventPublisher(self.instrument, self.prefix)

    def wait_for_sorter(self, pub, timeout: float) -> None:
        if self.transport == "zenoh":
            pub.wait_for_subscribers(timeout)
        else:
            pub.wait_for_subscribers(1, timeout)

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
