"""weldseam.graph: a small dataflow graph whose nodes exchange messages over Zenoh.

Public API::

    from weldseam.graph import Node, NodeIO, Message

A node subclasses :class:`Node`, declares ``inputs``/``outputs`` (port -> QoS,
``"latest"`` or ``"reliable"``) and is one loop over its messages: ``run``, whose
default body is ``on_input`` (a node with its own clock writes the loop itself).
``weldseam run GRAPH.toml`` starts the nodes a graph file lists, one process each,
and supervises them; from Python::

    summary = Supervisor(load_graph("cell.toml"), duration_s=10, quiet=True).run()

Zenoh is imported only when a graph runs.
"""

from weldseam.graph._bus import LocalBus
from weldseam.graph._graphfile import GraphSpec, NodeSpec, ZenohSettings, load_graph, node_types, register_node_types
from weldseam.graph._node import EXIT_FATAL, FatalNodeError, InputSpec, Node, NodeIO, OutputSpec
from weldseam.graph._qos import LATEST, QOS, RELIABLE
from weldseam.graph._supervisor import GraphFatalError, Supervisor
from weldseam.graph._zenoh import open_session, undeclare_all
from weldseam.graph.message import Message, MessageError, decode, encode, loan_message

__all__ = [
    "EXIT_FATAL",
    "FatalNodeError",
    "GraphFatalError",
    "GraphSpec",
    "InputSpec",
    "LATEST",
    "LocalBus",
    "Message",
    "MessageError",
    "Node",
    "NodeIO",
    "NodeSpec",
    "OutputSpec",
    "QOS",
    "RELIABLE",
    "Supervisor",
    "ZenohSettings",
    "decode",
    "encode",
    "load_graph",
    "loan_message",
    "node_types",
    "open_session",
    "register_node_types",
    "undeclare_all",
]
