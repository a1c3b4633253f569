"""The type library: ROS 2 Jazzy's standard types plus our own ``.msg`` definitions, for rosbags.

A bag embeds each connection's message definition in rosbag2's concatenated ``ros2msg`` format;
:class:`TypeLibrary` gives it (with our ``.msg`` texts verbatim, comments and units included) and the
RIHS01 hash the writer stores beside it. :func:`typestore_from_definitions` goes the other way, from
the definitions found in a bag to a typestore that decodes it. Pure: no rclpy.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from typing import Any, Iterable

from ..errors import MessageDefinitionError

INTERFACES = "dvsa_interfaces"
OWN_MESSAGES = ("ActuatorState", "ClutchState", "IdentificationResult")
SEPARATOR = "=" * 80 + "\n"


def interface_msg_dirs() -> list[Path]:
    """Candidate folders of dvsa_interfaces' ``.msg`` files, best first.

    1. the ament index (``AMENT_PREFIX_PATH``: a sourced ROS install or colcon workspace);
    2. ``share/dvsa_interfaces/msg`` of this interpreter's prefix (the pip-installed wheel);
    3. ``share/`` of the prefix the Python package is installed in (found without importing it);
    4. the source tree, ``src/dvsa_interfaces/msg`` next to this package.
    """
    dirs: list[Path] = []
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory

            dirs.append(Path(get_package_share_directory(INTERFACES)) / "msg")
        except Exception:  # noqa: BLE001 - not in the index: try the next place
            pass
    dirs.append(Path(sys.prefix) / "share" / INTERFACES / "msg")
    spec = importlib.util.find_spec(INTERFACES)
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/dvsa_interfaces/__init__.py
        dirs.append(Path(spec.origin).resolve().parents[4] / "share" / INTERFACES / "msg")
    # src/dvsa_bringup/dvsa_bringup/bag/types.py -> src/
    dirs.append(Path(__file__).resolve().parents[3] / INTERFACES / "msg")
    return dirs


def find_interface_msgs() -> dict[str, str]:
    """``{"dvsa_interfaces/msg/X": text of X.msg}`` from the first folder holding all of them.

    Raises
    ------
    MessageDefinitionError : no candidate folder holds every one of :data:`OWN_MESSAGES`.
    """
    tried = []
    for folder in interface_msg_dirs():
        tried.append(str(folder))
        files = {m: folder / f"{m}.msg" for m in OWN_MESSAGES}
        if all(f.is_file() for f in files.values()):
            return {f"{INTERFACES}/msg/{f.stem}": f.read_text(encoding="utf-8")
                    for f in sorted(folder.glob("*.msg"))}
    raise MessageDefinitionError(f"no folder with {', '.join(m + '.msg' for m in OWN_MESSAGES)} found; "
                                 f"tried {', '.join(tried)}")


class TypeLibrary:
    """A rosbags typestore plus the ``.msg`` texts to embed for each type.

    Definitions embedded in a bag are rosbag2's concatenated ``ros2msg`` format: the type's own
    text, then ``====...`` and ``MSG: pkg/Type`` sections for every nested type. Our own types keep
    their original ``.msg`` text (comments with units included); standard types come from
    ``Stores.ROS2_JAZZY``.
    """

    def __init__(self, typestore: Any, own_texts: dict[str, str]) -> None:
        self.typestore = typestore
        self.own_texts = dict(own_texts)

    @classmethod
    def for_graph(cls, own_texts: dict[str, str] | None = None) -> "TypeLibrary":
        """ROS 2 Jazzy's standard types plus dvsa_interfaces (found by :func:`find_interface_msgs`)."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        texts = find_interface_msgs() if own_texts is None else own_texts
        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict[str, Any] = {}
        for name, text in texts.items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        return cls(store, texts)

    def msgdef(self, msgtype: str) -> str:
        """The concatenated definition of ``msgtype`` to embed (MCAP schema, sqlite3 table)."""
        text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
        sections = text.split(SEPARATOR)
        if msgtype in self.own_texts:
            sections[0] = self.own_texts[msgtype].rstrip("\n") + "\n"
        for i in range(1, len(sections)):
            head, _, _ = sections[i].partition("\n")
            nested = head.removeprefix("MSG: ")
            full = nested if "/msg/" in nested else nested.replace("/", "/msg/", 1)
            if full in self.own_texts:
                sections[i] = f"{head}\n{self.own_texts[full].rstrip(chr(10))}\n"
        return SEPARATOR.join(sections)

    def rihs01(self, msgtype: str) -> str:
        """The type's RIHS01 hash (equal to rosidl's, checked against the generated JSON)."""
        return str(self.typestore.hash_rihs01(msgtype))


def typestore_from_definitions(definitions: Iterable[tuple[str, str]]) -> Any:
    """A typestore with the types of ``(msgtype, ros2msg text)`` pairs read from a bag."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    types: dict[str, Any] = {}
    for msgtype, text in definitions:
        if text:
            types.update(get_types_from_msg(text, msgtype))
    store.register(types)
    return store
