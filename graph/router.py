"""``weldseam router``: a Zenoh session in router mode, for cells that span hosts.

Closed by default: without ``--listen`` (or listen endpoints in ``--config``) it
listens on loopback only (``tcp/127.0.0.1:7447``). Serving any other address
without TLS, authentication and access control gets a loud warning, since every
host that reaches the port could then command the robot.

Equivalent to ``zenohd -c FILE --listen ENDPOINT`` (eclipse-zenoh's router
binary, which adds plugins such as the REST API); both read the same JSON5
config, so authentication, access control and TLS are set up once.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

from weldseam.errors import InputError

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


_PATH_KEYS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
)


def resolve_config_paths(cfg, base_dir: str) -> None:
    """Make the file paths of a Zenoh config absolute, relative to the config file's folder."""
    import os

    for key in _PATH_KEYS:
        try:
            value = json.loads(cfg.get_json(key) or "null")
        except Exception:
            continue
        if isinstance(value, str) and value and not os.path.isabs(value):
            path = os.path.join(base_dir, value)
            if not os.path.isfile(path):
                raise InputError(f"{key}: file not found: {path}")
            cfg.insert_json5(key, json.dumps(path))


def router_config(listen: list[str] | None, config: str | None):
    import os

    import zenoh

    if config is not None:
        if not os.path.isfile(config):
            raise InputError("Zenoh config file not found", config)
        try:
            cfg = zenoh.Config.from_file(config)
        except Exception as exc:
            raise InputError(f"bad Zenoh config ({str(exc).split(' at /')[0]})", config) from None
    else:
        cfg = zenoh.Config()
    if config is not None:
        resolve_config_paths(cfg, os.path.dirname(os.path.abspath(config)))
    cfg.insert_json5("mode", '"router"')
    configured = json.loads(cfg.get_json("listen/endpoints") or "null")
    if listen:
        endpoints = list(listen)
    elif config is not None and isinstance(configured, list) and configured:
        endpoints = configured
    else:
        endpoints = [DEFAULT_LISTEN]
    try:
        cfg.insert_json5("listen/endpoints", json.dumps(endpoints))
    except Exception as exc:
        raise InputError(f"bad listen endpoint ({str(exc).split(' at /')[0]})") from None
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg, endpoints


def endpoint_host(endpoint: str) -> str:
    """The address part of a Zenoh endpoint: ``tcp/10.0.0.1:7447#iface=eth0`` -> ``10.0.0.1``."""
    locator = endpoint.split("#", 1)[0].split("?", 1)[0]
    address = locator.split("/", 1)[1] if "/" in locator else locator
    host = address.rsplit(":", 1)[0] if address.count(":") == 1 or address.startswith("[") else address
    return host.strip("[]")


def is_loopback(endpoint: str) -> bool:
    import ipaddress

    host = endpoint_host(endpoint)
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False        # a name or a wildcard: reachable from elsewhere as far as we know


def exposure_warnings(endpoints: list[str], *, auth: bool, acl: bool) -> list[str]:
    """One line per endpoint that other hosts can reach without TLS, authentication and access control."""
    out = []
    for ep in endpoints:
        if is_loopback(ep):
            continue
        missing = [what for what, ok in (("TLS", ep.startswith(("tls/", "quic/"))), ("authentication", auth),
                                          ("access control", acl)) if not ok]
        if missing:
            out.append(f"WARNING: the router serves {ep} to the network without {', '.join(missing)}: any host "
                       f"that reaches it can publish seams and stop, resume or home the robot. Use "
                       f"--config graph/cells/secure/router.json5 (docs/graph.md, 'Two hosts, secure by default') "
                       f"or listen on loopback only.")
    return out


def run_router(listen: list[str] | None = None, config: str | None = None, duration_s: float | None = None) -> int:
    import zenoh

    cfg, endpoints = router_config(listen, config)
    acl = json.loads(cfg.get_json("access_control/enabled") or "false")
    auth = json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file") or "null") is not None
    for line in exposure_warnings(endpoints, auth=auth, acl=acl):
        sys.stderr.write(line + "\n")
    sys.stderr.flush()
    try:
        session = zenoh.open(cfg)
    except Exception as exc:
        raise InputError(f"cannot start the router ({str(exc).split(' at /')[0]})", config) from None
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    print(f"router {session.info.zid()} listening on {', '.join(endpoints)} "
          f"(auth {'on' if auth else 'off'}, access control {'on' if acl else 'off'})", flush=True)
    t0 = time.monotonic()
    try:
        while not stop.wait(0.2):
            if duration_s is not None and time.monotonic() - t0 >= duration_s:
                break
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        session.close()
    sys.stdout.flush()
    return 0
