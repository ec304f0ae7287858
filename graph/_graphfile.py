"""Graph files (TOML): parse, resolve and validate everything before a node starts.

Every problem is reported as ``<file>:<line>: <what>`` (an :class:`InputError`,
exit status 2): unknown node, dangling or unconnected input, bad key expression,
duplicate name, unknown QoS, unknown key, missing file. docs/graph.md lists
every key; ``graph/cells/`` has examples.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from weldseam.errors import InputError
from weldseam.graph._node import FatalNodeError, InputSpec, Node, OutputSpec
from weldseam.graph._qos import QOS
from weldseam.graph._tomlpos import key_lines, line_of

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
_MODES = ("peer", "client", "router")
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/.+")
# IP transports need host:port (an IPv6 host in brackets); then optional ?metadata / #config
_IP_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})([?#].*)?$")


def endpoint_problem(endpoint: str) -> str | None:
    """Why ``endpoint`` is not a usable Zenoh endpoint, or None."""
    if not _ENDPOINT.match(endpoint):
        return f"bad zenoh endpoint {endpoint!r} (expected <protocol>/<address>, e.g. tcp/10.0.0.2:7447)"
    if endpoint.split("/", 1)[0] in ("tcp", "udp", "tls", "quic", "ws"):
        m = _IP_ENDPOINT.match(endpoint)
        if not m:
            return f"bad zenoh endpoint {endpoint!r}: needs <host>:<port>, e.g. tcp/10.0.0.2:7447"
        if not 0 <= int(m.group(3)) <= 65535:
            return f"bad zenoh endpoint {endpoint!r}: port {m.group(3)} is not 0..65535"
    return None

_GRAPH_KEYS = {"name", "prefix", "stats_period_s", "report", "heartbeat_s", "hang_periods", "stale_periods"}
_REPORT_KEYS = {"end_to_end", "seams", "commands", "tracking"}
_ZENOH_KEYS = {"mode", "connect", "listen", "shm", "shm_pool_mb", "multicast_scouting", "lease_ms",
               "config", "user", "password", "password_file", "dictionary_file", "root_ca", "cert", "key",
               "mtls", "acl", "insert"}
_ZENOH_FILES = ("config", "password_file", "dictionary_file", "root_ca", "cert", "key", "acl")
_HOST_KEYS = {"zenoh", "description"}
_NODE_KEYS = {"name", "node", "host", "process", "restart", "params", "inputs", "outputs"}
_INPUT_KEYS = {"from", "key", "qos", "timeout_s", "external"}
_OUTPUT_KEYS = {"key", "qos"}


@dataclass(frozen=True)
class ZenohSettings:
    """The ``[zenoh]`` table (with a host's overrides applied). Paths are absolute."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    shm: bool = True
    shm_pool_mb: float = 64.0
    multicast_scouting: bool = False
    lease_ms: int | None = None
    config: str | None = None
    user: str | None = None
    password: str | None = None
    password_file: str | None = None
    dictionary_file: str | None = None
    root_ca: str | None = None
    cert: str | None = None
    key: str | None = None
    mtls: bool = False
    acl: str | None = None
    insert: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class NodeSpec:
    name: str
    target: str                      # "module:Class"
    cls: type
    params: dict[str, Any]
    inputs: dict[str, InputSpec]
    outputs: dict[str, OutputSpec]
    host: str | None
    process: str
    restart: bool
    line: int | None


@dataclass(frozen=True)
class GraphSpec:
    path: str
    name: str
    prefix: str
    stats_period_s: float
    report: dict[str, str]
    zenoh: ZenohSettings
    hosts: dict[str, ZenohSettings]
    nodes: dict[str, NodeSpec]
    heartbeat_s: float = 0.1
    hang_periods: int = 10
    #: a node downstream takes an upstream node whose heartbeat it has not heard for this many
    #: periods as down (the robot holds), long before the supervisor's hang_periods kill it
    stale_periods: int = 5

    def zenoh_for(self, host: str | None) -> ZenohSettings:
        return self.hosts.get(host, self.zenoh) if host else self.zenoh

    def nodes_on(self, host: str | None) -> list[NodeSpec]:
        """Nodes that ``weldseam run --host HOST`` starts (all of them without a host)."""
        if host is None:
            return list(self.nodes.values())
        return [n for n in self.nodes.values() if n.host == host]

    def processes(self, host: str | None = None) -> dict[str, list[NodeSpec]]:
        out: dict[str, list[NodeSpec]] = {}
        for n in self.nodes_on(host):
            out.setdefault(n.process, []).append(n)
        return out

    @property
    def stats_key(self) -> str:
        return f"{self.prefix}/_stats"

    @property
    def heartbeat_key(self) -> str:
        return f"{self.prefix}/_hb"

    @property
    def health_key(self) -> str:
        return f"{self.prefix}/_health"

    def producers(self, name: str) -> set[str]:
        """Nodes that publish on a key one of ``name``'s inputs subscribes to."""
        from weldseam.graph._bus import key_matches

        keys = [i.key for i in self.nodes[name].inputs.values()]
        return {other.name for other in self.nodes.values() if other.name != name
                and any(key_matches(k, o.key) or key_matches(o.key, k) for k in keys for o in other.outputs.values())}

    def upstream(self, name: str) -> set[str]:
        """Every node whose data reaches ``name`` (producers, their producers, ...)."""
        seen: set[str] = set()
        todo = [name]
        while todo:
            for p in self.producers(todo.pop()):
                if p not in seen and p != name:
                    seen.add(p)
                    todo.append(p)
        return seen


class _Ctx:
    def __init__(self, path: str, text: str):
        self.path = path
        self.dir = Path(path).resolve().parent
        self.lines = key_lines(text)

    def error(self, where: tuple, what: str) -> InputError:
        line = line_of(self.lines, where)
        return InputError(what, f"{self.path}:{line}" if line else self.path)

    def line(self, where: tuple) -> int | None:
        return line_of(self.lines, where)


def key_expr_problem(key: str, *, concrete: bool = False) -> str | None:
    """Why ``key`` is not a valid Zenoh key expression (None when it is)."""
    if not isinstance(key, str) or not key:
        return "empty key expression"
    import zenoh

    try:
        zenoh.KeyExpr(key)
    except Exception as exc:  # ZError: "Invalid Key Expr `x`: reason at /path/file.rs:123."
        text = str(exc).split(" at /")[0].rstrip(".")
        return text.replace("Invalid Key Expr", "invalid key expression")
    if concrete and any(ch in key for ch in "*$"):
        return f"key expression {key!r} has wildcards: an output needs one concrete key"
    return None


#: graph-file node name -> "module:Class", what register_node_types added; node_types() adds the
#: mappings the entry-point group ``weldseam.node_types`` declares (pyproject.toml: the
#: application's weldseam.nodes.BUILTIN_NODES), so the runtime never imports a node list (dora-rs)
_NODE_TYPES: dict[str, str] = {}
_DECLARED: dict[str, str] | None = None


def register_node_types(types: dict[str, str]) -> None:
    """Let graph files name nodes: ``{"name": "module:Class"}`` (later registrations win)."""
    _NODE_TYPES.update(types)


def node_types() -> dict[str, str]:
    """Every node name a graph file may use -> "module:Class"."""
    global _DECLARED
    if _DECLARED is None:
        from weldseam.plugins import entry_points

        _DECLARED = {}
        for declared in entry_points("weldseam.node_types").values():
            _DECLARED.update(declared.load())
    return {**_DECLARED, **_NODE_TYPES}


def resolve_node_class(target: str) -> tuple[str, type]:
    """Registered name (:func:`node_types`) or ``module:Class`` -> (target, class)."""
    types = node_types()
    spec = types.get(target, target)
    if ":" not in spec:
        known = ", ".join(sorted(types))
        raise LookupError(f"unknown node {target!r} (built-in nodes: {known}; or give module:Class)")
    module_name, _, cls_name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise LookupError(f"node {target!r}: cannot import {module_name} ({exc})") from None
    cls = getattr(module, cls_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise LookupError(f"node {target!r}: {spec} is not a weldseam.graph.Node subclass")
    return spec, cls


def _param_problem(cls: type, params: dict[str, Any]) -> str | None:
    try:
        sig = inspect.signature(cls.__init__)
    except (TypeError, ValueError):
        return None
    ps = list(sig.parameters.values())[1:]
    if any(p.kind is p.VAR_KEYWORD for p in ps):
        return None
    names = {p.name for p in ps if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    unknown = sorted(set(params) - names)
    if unknown:
        return f"unknown parameter {unknown[0]!r} of {cls.__name__} (parameters: {', '.join(sorted(names)) or 'none'})"
    missing = [p.name for p in ps if p.default is p.empty and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
               and p.name not in params]
    if missing:
        return f"{cls.__name__} needs parameter {missing[0]!r}"
    return None


def _substitute(value: Any, graph_dir: str) -> Any:
    """``$(dirname)`` in a string parameter is the graph file's folder (as in ROS 2 launch files),
    so a cell can name files that ship beside it: ``model = "$(dirname)/calibration.json"``."""
    if isinstance(value, str):
        return value.replace("$(dirname)", graph_dir)
    if isinstance(value, list):
        return [_substitute(v, graph_dir) for v in value]
    if isinstance(value, dict):
        return {k: _substitute(v, graph_dir) for k, v in value.items()}
    return value


def load_graph(path: str | os.PathLike) -> GraphSpec:
    """Read and validate a graph file; raise InputError naming the file and line."""
    path = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("graph file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read graph file ({exc})", path) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        where = f"{path}:{m.group(1)}" if m else path
        reason = re.sub(r" \(at line .*", "", str(exc))
        raise InputError(f"not valid TOML ({reason})", where) from None
    return parse_graph(doc, _Ctx(path, text))


def _unknown(ctx: _Ctx, table: dict, allowed: set, where: tuple, what: str) -> None:
    for key in table:
        if key not in allowed:
            raise ctx.error(where + (key,), f"unknown key {key!r} in {what} (allowed: {', '.join(sorted(allowed))})")


def _port_table(ctx: _Ctx, table: dict, where: tuple, kind: str, declared: dict, nname: str, spec: str,
                form: str) -> dict:
    """A node's ``inputs`` or ``outputs`` table (``kind``), every key a port its class declares."""
    doc = table.get(kind, {})
    if not isinstance(doc, dict):
        raise ctx.error(where + (kind,), f"{kind} must be a table: {form}")
    for port in doc:
        if port not in declared:
            raise ctx.error(where + (kind, port), f"node {nname!r} ({spec}) has no {kind[:-1]} {port!r} "
                                                  f"({kind}: {', '.join(declared) or 'none'})")
    return doc


def _zenoh(ctx: _Ctx, table: Any, where: tuple, base: ZenohSettings) -> ZenohSettings:
    if not isinstance(table, dict):
        raise ctx.error(where, "[zenoh] must be a table")
    _unknown(ctx, table, _ZENOH_KEYS, where, "[zenoh]")
    values: dict[str, Any] = {}
    for key, value in table.items():
        at = where + (key,)
        if key == "mode":
            if value not in _MODES:
                raise ctx.error(at, f"zenoh mode {value!r} unknown (choose from {', '.join(_MODES)})")
        elif key in ("connect", "listen"):
            if isinstance(value, str):
                value = [value]
            if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
                raise ctx.error(at, f"zenoh {key} must be a list of endpoints like \"tcp/127.0.0.1:7447\"")
            for v in value:
                problem = endpoint_problem(v)
                if problem:
                    raise ctx.error(at, problem)
            value = tuple(value)
        elif key in ("shm", "multicast_scouting", "mtls"):
            if not isinstance(value, bool):
                raise ctx.error(at, f"zenoh {key} must be true or false")
        elif key in ("shm_pool_mb", "lease_ms"):
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value <= 0:
                raise ctx.error(at, f"zenoh {key} must be a positive number")
        elif key in _ZENOH_FILES:
            if not isinstance(value, str):
                raise ctx.error(at, f"zenoh {key} must be a file path")
            p = Path(value) if os.path.isabs(value) else ctx.dir / value
            if not p.is_file():
                raise ctx.error(at, f"zenoh {key} file not found: {p}")
            value = str(p)
        elif key in ("user", "password"):
            if not isinstance(value, str):
                raise ctx.error(at, f"zenoh {key} must be a string")
        elif key == "insert":
            if not isinstance(value, dict):
                raise ctx.error(at, "zenoh insert must be a table of Zenoh config paths -> values")
        values[key] = value
    out = replace(base, **values)
    if (out.cert is None) != (out.key is None):
        raise ctx.error(where, "zenoh cert and key go together (the host's TLS certificate and its private key)")
    return out


def _input(ctx: _Ctx, value: Any, where: tuple) -> tuple[str, dict[str, Any]]:
    if isinstance(value, str):
        return value, {}
    if isinstance(value, dict):
        _unknown(ctx, value, _INPUT_KEYS, where, "an input")
        src = value.get("from", value.get("key"))
        if "from" in value and "key" in value:
            raise ctx.error(where, "an input names either 'from' (node/port) or 'key' (key expression), not both")
        if not isinstance(src, str):
            raise ctx.error(where, "an input needs 'from = \"node/port\"' or 'key = \"key/expression\"'")
        return src, value
    raise ctx.error(where, "an input is \"node/port\", a key expression or an inline table")


def parse_graph(doc: dict[str, Any], ctx: _Ctx) -> GraphSpec:
    top_allowed = {"graph", "zenoh", "hosts", "nodes"}
    _unknown(ctx, doc, top_allowed, (), "the graph file")
    graph = doc.get("graph", {})
    if not isinstance(graph, dict):
        raise ctx.error(("graph",), "[graph] must be a table")
    _unknown(ctx, graph, _GRAPH_KEYS, ("graph",), "[graph]")
    name = graph.get("name", Path(ctx.path).stem)
    if not isinstance(name, str) or not _NAME.match(name):
        raise ctx.error(("graph", "name"), f"graph name {name!r}: letters, digits, '_' and '-' only")
    prefix = graph.get("prefix", f"weldseam/{name}")
    problem = key_expr_problem(prefix, concrete=True) if isinstance(prefix, str) else "prefix must be a string"
    if problem:
        raise ctx.error(("graph", "prefix"), problem)
    period = graph.get("stats_period_s", 2.0)
    if not isinstance(period, (int, float)) or isinstance(period, bool) or period <= 0:
        raise ctx.error(("graph", "stats_period_s"), "stats_period_s must be a positive number of seconds")
    heartbeat_s = graph.get("heartbeat_s", 0.1)
    if not isinstance(heartbeat_s, (int, float)) or isinstance(heartbeat_s, bool) or not 0.01 <= heartbeat_s <= 10:
        raise ctx.error(("graph", "heartbeat_s"), "heartbeat_s must be 0.01..10 seconds")
    hang_periods = graph.get("hang_periods", 10)
    if not isinstance(hang_periods, int) or isinstance(hang_periods, bool) or not 2 <= hang_periods <= 1000:
        raise ctx.error(("graph", "hang_periods"), "hang_periods must be an integer 2..1000")
    stale_periods = graph.get("stale_periods", 5)
    if not isinstance(stale_periods, int) or isinstance(stale_periods, bool) or not 2 <= stale_periods <= 1000:
        raise ctx.error(("graph", "stale_periods"), "stale_periods must be an integer 2..1000")
    if stale_periods > hang_periods:
        raise ctx.error(("graph", "stale_periods"), "stale_periods must not exceed hang_periods")

    zenoh_settings = _zenoh(ctx, doc.get("zenoh", {}), ("zenoh",), ZenohSettings())
    hosts_doc = doc.get("hosts", {})
    if not isinstance(hosts_doc, dict):
        raise ctx.error(("hosts",), "[hosts] must hold one table per host ([hosts.vision], [hosts.robot])")
    hosts: dict[str, ZenohSettings] = {}
    for host, table in hosts_doc.items():
        where = ("hosts", host)
        if not isinstance(table, dict):
            raise ctx.error(where, f"[hosts.{host}] must be a table")
        if not _NAME.match(host):
            raise ctx.error(where, f"host name {host!r}: letters, digits, '_' and '-' only")
        _unknown(ctx, table, _HOST_KEYS, where, f"[hosts.{host}]")
        hosts[host] = _zenoh(ctx, table.get("zenoh", {}), where + ("zenoh",), zenoh_settings)

    nodes_doc = doc.get("nodes", [])
    if isinstance(nodes_doc, dict):
        raise ctx.error(("nodes",), "nodes are [[nodes]] tables (an array of tables), not [nodes]")
    if not isinstance(nodes_doc, list) or not nodes_doc:
        raise ctx.error(("nodes",) if "nodes" in doc else (), "the graph has no [[nodes]]")

    # Pass 1: names, classes, outputs (inputs may refer to any node, earlier or later).
    raw: list[tuple[tuple, dict, str, type]] = []
    outputs_by_node: dict[str, dict[str, OutputSpec]] = {}
    output_keys: dict[str, str] = {}
    for i, table in enumerate(nodes_doc):
        where = ("nodes", i)
        if not isinstance(table, dict):
            raise ctx.error(where, "each [[nodes]] entry must be a table")
        _unknown(ctx, table, _NODE_KEYS, where, "[[nodes]]")
        nname = table.get("name")
        if not isinstance(nname, str):
            raise ctx.error(where, "a [[nodes]] table needs name = \"...\"")
        if not _NAME.match(nname):
            raise ctx.error(where + ("name",), f"node name {nname!r}: letters, digits, '_' and '-' only")
        if nname in outputs_by_node:
            raise ctx.error(where + ("name",), f"duplicate node name {nname!r}")
        target = table.get("node")
        if not isinstance(target, str):
            raise ctx.error(where, f"node {nname!r} needs node = \"<built-in name>\" or \"module:Class\"")
        try:
            spec, cls = resolve_node_class(target)
        except LookupError as exc:
            raise ctx.error(where + ("node",), str(exc)) from None
        for port, qos in {**dict(cls.inputs), **dict(cls.outputs)}.items():
            if qos not in QOS:
                raise ctx.error(where + ("node",), f"{spec} declares port {port!r} with unknown QoS {qos!r}")
        outs_doc = _port_table(ctx, table, where, "outputs", cls.outputs, nname, spec, 'port = "key" or {key, qos}')
        outs: dict[str, OutputSpec] = {}
        for port, qos in cls.outputs.items():
            at = where + ("outputs", port)
            value = outs_doc.get(port, {})
            if isinstance(value, str):
                value = {"key": value}
            if not isinstance(value, dict):
                raise ctx.error(at, "an output is \"key/expression\" or {key = ..., qos = ...}")
            _unknown(ctx, value, _OUTPUT_KEYS, at, "an output")
            key = value.get("key", f"{prefix}/{nname}/{port}")
            q = value.get("qos", qos)
            if q not in QOS:
                raise ctx.error(at + ("qos",) if "qos" in value else at,
                                f"unknown QoS {q!r} (choose from {', '.join(QOS)})")
            problem = key_expr_problem(key, concrete=True)
            if problem:
                raise ctx.error(at, problem)
            if key in output_keys:
                raise ctx.error(at, f"output key {key!r} is already published by {output_keys[key]}")
            output_keys[key] = f"{nname}/{port}"
            outs[port] = OutputSpec(key, q)
        outputs_by_node[nname] = outs
        raw.append((where, table, spec, cls))

    # Pass 2: inputs, params, placement.
    nodes: dict[str, NodeSpec] = {}
    for where, table, spec, cls in raw:
        nname = table["name"]
        ins_doc = _port_table(ctx, table, where, "inputs", cls.inputs, nname, spec,
                              'port = "node/port" or a key expression')
        optional = set(getattr(cls, "optional_inputs", ()) or ())
        watchdogs = dict(getattr(cls, "watchdog", {}) or {})
        ins: dict[str, InputSpec] = {}
        for port, qos in cls.inputs.items():
            at = where + ("inputs", port)
            if port not in ins_doc:
                if port in optional:
                    continue
                raise ctx.error(where + ("inputs",) if "inputs" in table else where,
                                f"input {port!r} of node {nname!r} is not connected (dangling input)")
            src, opts = _input(ctx, ins_doc[port], at)
            q = opts.get("qos", qos)
            if q not in QOS:
                raise ctx.error(at, f"unknown QoS {q!r} (choose from {', '.join(QOS)})")
            timeout = opts.get("timeout_s", watchdogs.get(port))
            if timeout is not None and (not isinstance(timeout, (int, float)) or isinstance(timeout, bool)
                                        or timeout <= 0):
                raise ctx.error(at, "timeout_s must be a positive number of seconds")
            external = opts.get("external", False)
            if not isinstance(external, bool):
                raise ctx.error(at, "external must be true or false")
            if "key" in opts or src.count("/") >= 2:
                problem = key_expr_problem(src)
                if problem:
                    raise ctx.error(at, problem)
                if not external and not any(_intersects(src, k) for k in output_keys):
                    raise ctx.error(at, f"input {port!r} of node {nname!r}: no node of this graph publishes on "
                                        f"{src!r} (dangling input; add external = true if a process outside "
                                        f"the graph publishes it)")
                key = src
            else:
                other, _, oport = src.partition("/")
                if other not in outputs_by_node:
                    raise ctx.error(at, f"input {port!r} of node {nname!r} comes from {src!r}, but there is no "
                                        f"node {other!r} (dangling input)")
                outs = outputs_by_node[other]
                if not oport and len(outs) == 1:
                    oport = next(iter(outs))
                if oport not in outs:
                    raise ctx.error(at, f"input {port!r} of node {nname!r} comes from {src!r}, but node {other!r} "
                                        f"has no output {oport!r} (outputs: {', '.join(outs) or 'none'})")
                key = outs[oport].key
            ins[port] = InputSpec(key, q, None if timeout is None else float(timeout))
        params = table.get("params", {})
        if not isinstance(params, dict):
            raise ctx.error(where + ("params",), "params must be a table")
        params = _substitute(params, str(ctx.dir))
        problem = _param_problem(cls, params)
        if problem:
            raise ctx.error(where + ("params",), f"node {nname!r}: {problem}")
        try:
            cls.check_params(dict(params))
        except (FatalNodeError, InputError, ValueError, TypeError) as exc:
            raise ctx.error(where + ("params",) if "params" in table else where, f"node {nname!r}: {exc}") from None
        host = table.get("host")
        if host is not None and (not isinstance(host, str) or (hosts and host not in hosts)):
            raise ctx.error(where + ("host",), f"node {nname!r}: host {host!r} is not listed under [hosts] "
                                               f"({', '.join(hosts) or 'none'})")
        process = table.get("process", nname)
        if not isinstance(process, str) or not _NAME.match(process):
            raise ctx.error(where + ("process",), f"process {process!r}: letters, digits, '_' and '-' only")
        restart = table.get("restart", True)
        if not isinstance(restart, bool):
            raise ctx.error(where + ("restart",), "restart must be true or false")
        nodes[nname] = NodeSpec(nname, spec, cls, dict(params), ins, outputs_by_node[nname], host, process,
                                restart, ctx.line(where))

    _check_acyclic(ctx, nodes, raw)

    hosts_of_process: dict[str, set] = {}
    for n in nodes.values():
        hosts_of_process.setdefault(n.process, set()).add(n.host)
    for pname, hs in hosts_of_process.items():
        if len(hs) > 1:
            n = next(n for n in nodes.values() if n.process == pname)
            raise ctx.error(("nodes",), f"process {pname!r} holds nodes of different hosts ({', '.join(map(str, hs))})")

    report = graph.get("report", {})
    if not isinstance(report, dict):
        raise ctx.error(("graph", "report"), "[graph.report] must be a table")
    _unknown(ctx, report, _REPORT_KEYS, ("graph", "report"), "[graph.report]")
    for key, ref in report.items():
        at = ("graph", "report", key)
        if not isinstance(ref, str):
            raise ctx.error(at, f"report {key} must be \"node/port\" or \"node\"")
        rnode, _, rport = ref.partition("/")
        if rnode not in nodes:
            raise ctx.error(at, f"report {key}: no node {rnode!r}")
        if key != "tracking" and rport not in nodes[rnode].outputs:
            raise ctx.error(at, f"report {key}: node {rnode!r} has no output {rport!r}")
    return GraphSpec(ctx.path, name, prefix, float(period), dict(report), zenoh_settings, hosts, nodes,
                     float(heartbeat_s), int(hang_periods), int(stale_periods))


def _check_acyclic(ctx: _Ctx, nodes: dict[str, NodeSpec], raw: list) -> None:
    """A node fed by its own output, or a ring of nodes feeding each other, never settles
    (every message makes more): refuse them, naming the input that closes the loop."""
    where_of = {table["name"]: where for where, table, _, _ in raw}

    def feeding(name: str, port: str) -> list[str]:
        key = nodes[name].inputs[port].key
        return [o.name for o in nodes.values()
                if any(_intersects(key, out.key) or _intersects(out.key, key) for out in o.outputs.values())]

    for name, spec in nodes.items():
        for port in spec.inputs:
            if name in feeding(name, port):
                raise ctx.error(where_of[name] + ("inputs", port),
                                f"input {port!r} of node {name!r} is fed by its own output (a self-loop)")
    state: dict[str, int] = {}          # 1 on the current path, 2 done
    path: list[tuple[str, str]] = []

    def visit(name: str) -> None:
        state[name] = 1
        for port in nodes[name].inputs:
            for src in feeding(name, port):
                path.append((name, port))
                if state.get(src) == 1:
                    ring = [n for n, _ in path[[n for n, _ in path].index(src):]] if src in [n for n, _ in path] \
                        else [name]
                    loop = " <- ".join(ring + [src])
                    raise ctx.error(where_of[name] + ("inputs", port),
                                    f"the graph has a cycle: {loop} (input {port!r} of node {name!r} closes it)")
                if state.get(src) != 2:
                    visit(src)
                path.pop()
        state[name] = 2

    for name in nodes:
        if name not in state:
            visit(name)


def _intersects(a: str, b: str) -> bool:
    from weldseam.graph._bus import key_matches

    return key_matches(a, b)
