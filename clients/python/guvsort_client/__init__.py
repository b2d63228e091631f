"""guvsort_client — talk to the guvsort sorter from Python, no Rust needed.

* :mod:`guvsort_client.wire` — ctypes mirrors of the wire types (byte layout checked
  against ``guvsort proto --layout --json`` by the tests), building and decoding.
* :mod:`guvsort_client.iox` — iceoryx2 (shared memory, same host; needs ``iceoryx2``).
* :mod:`guvsort_client.zen` — zenoh (TCP; needs ``eclipse-zenoh``).
* ``python -m guvsort_client.replay FILE.rtdc --to iceoryx2|zenoh`` — publish a
  measurement as acquisition software would and summarise the decisions.
* ``python -m guvsort_client.gate --from iceoryx2|zenoh`` — example sort-gate driver.

Transport modules are imported lazily so that ``wire`` works without either binding.
"""

from . import wire
from .wire import PROTO_VERSION

__all__ = ["wire", "PROTO_VERSION"]
__version__ = "0.1.0"
