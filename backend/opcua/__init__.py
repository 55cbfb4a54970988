"""The OPC UA server beside the REST API (``gantrycal serve --opcua``): see docs/plc.md.

- :mod:`.nodes`: the documented variables (node ids ``ns=<urn:gantrycal>;s=...``) and how
  their values are read from the service;
- :mod:`.methods`: the methods (PushTcp, StartSession, ...) calling the Service methods the
  REST routers call, each answering a status, the REST error code and sentence;
- :mod:`.server`: asyncua wiring, security (token → username/password over Basic256Sha256
  SignAndEncrypt, anonymous read-only), certificates in ``--data-dir``, change publishing.
"""

from .server import DEFAULT_URL, NAMESPACE, OpcUaServer, start_opcua

__all__ = ["DEFAULT_URL", "NAMESPACE", "OpcUaServer", "start_opcua"]
