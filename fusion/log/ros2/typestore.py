"""The message types of a bag: the ROS distribution's standard types plus the definitions the bag embeds.

MCAP bags (and sqlite3 bags from Jazzy on) carry each topic's message definition; older sqlite3 bags
carry none, so the distribution's store has to supply them. An embedded definition wins over the store's
(it is what the bag was written with); one that cannot be parsed is reported and its topic treated as
of unknown type, never a failure of the whole bag.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

log = logging.getLogger(__name__)

_STORES = {"humble": Stores.ROS2_HUMBLE, "iron": Stores.ROS2_IRON, "jazzy": Stores.ROS2_JAZZY,
           "kilted": Stores.ROS2_KILTED}
DEFAULT_DISTRO = "jazzy"


@dataclass
class BagTypes:
    typestore: object
    distro: str
    problems: list[str] = field(default_factory=list)

    def known(self, msgtype: str) -> bool:
        return msgtype in self.typestore.types


def _embedded(connection) -> dict:
    msgdef = connection.msgdef
    if msgdef.format == MessageDefinitionFormat.MSG:
        return get_types_from_msg(msgdef.data, connection.msgtype)
    if msgdef.format == MessageDefinitionFormat.IDL:
        sep = "=" * 80 + "\n"
        if not msgdef.data.startswith(f"{sep}IDL: "):
            return get_types_from_idl(msgdef.data)
        types: dict = {}
        for part in msgdef.data.split(sep)[1:]:      # "IDL: pkg/msg/Type" then the IDL text, per type
            types.update(get_types_from_idl(part.split("\n", 1)[1]))
        return types
    return {}


def bag_types(connections, distro: str = "auto", bag_distro: str | None = None) -> BagTypes:
    """The typestore for a bag's connections. ``distro`` ``auto`` takes the bag's own (``bag_distro``,
    from its metadata) when it is one rosbags knows, else ``DEFAULT_DISTRO``."""
    name = distro if distro != "auto" else (bag_distro if bag_distro in _STORES else DEFAULT_DISTRO)
    base = get_typestore(_STORES[name])
    problems: list[str] = []
    embedded: dict = {}
    for connection in connections:
        try:
            embedded.update(_embedded(connection))
        except Exception as exc:  # a definition rosbags cannot parse makes only its topic unreadable
            problems.append(f"{connection.topic}: its embedded definition of {connection.msgtype} cannot be "
                            f"parsed ({type(exc).__name__}: {exc}); read as an unknown type")
    store = get_typestore(Stores.EMPTY)
    typs = dict(embedded)
    typs.update({k: v for k, v in base.fielddefs.items() if k not in embedded})
    try:
        store.register(typs)
    except Exception as exc:  # an inconsistent embedded set: fall back to the distribution's types alone
        problems.append(f"the bag's embedded definitions are inconsistent ({exc}); using the {name} types only")
        store = base
    for problem in problems:
        log.warning(problem)
    return BagTypes(store, name, problems)
