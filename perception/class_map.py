"""Which of a detection model's classes are vehicles, and which skyrelay vehicle type each is.

By default a model's class names (its ``names`` metadata) are read as words: COCO's and
VisDrone's spellings and a few common ones of user-trained models (``vehicle``, ``lorry``).
A model whose names mean nothing (``'0'..'9'``) or something else takes an explicit map,
``parse_class_map("car=2,truck=7")``: skyrelay type ``=`` the model's class index or name,
repeated for several classes of one type (``car=0,car=1``). A names file (one class name a
line, line ``i`` naming class ``i``; or ``i: name`` lines) replaces the model's names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# skyrelay's vehicle classes, as COCO ids (van has none in COCO: it counts as a car).
VEHICLE_CLASS_IDS = {"car": 2, "van": 2, "motorcycle": 3, "bus": 5, "truck": 7}
# Model class names, lower case, that mean a skyrelay class.
NAME_ALIASES = {"car": "car", "cars": "car", "vehicle": "car", "vehicles": "car",
                "van": "van", "truck": "truck", "lorry": "truck", "bus": "bus",
                "motorcycle": "motorcycle", "motor": "motorcycle", "motorbike": "motorcycle"}
CLASS_MAP_FORM = "TYPE=CLASS[,TYPE=CLASS...] such as car=2,truck=7 (TYPE: car, van, truck, " \
                 "bus, motorcycle; CLASS: the model's class index or name)"


class ClassMapError(ValueError):
    """A ``--classes`` value that cannot be read; the message names it."""


def parse_class_map(text: str) -> tuple[tuple[str, str], ...]:
    """``"car=2,truck=7"`` -> ``(("car", "2"), ("truck", "7"))``; ``ClassMapError`` names a
    bad entry."""
    pairs = []
    for entry in (part.strip() for part in text.split(",")):
        kind, sep, cls = (s.strip() for s in entry.partition("="))
        if not sep or not cls or kind.lower() not in VEHICLE_CLASS_IDS:
            raise ClassMapError(f"class map entry {entry!r} of {text!r}: expected "
                                f"{CLASS_MAP_FORM}")
        pairs.append((kind.lower(), cls))
    return tuple(pairs)


def read_names_file(path: Path) -> tuple[str, ...]:
    """Class names from a file: one a line, or ``i: name`` lines for ``i`` = 0..nc-1."""
    try:
        lines = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    except OSError as e:
        raise ClassMapError(f"{path}: cannot read class names ({e.strerror or e})") from e
    lines = [line for line in lines if line and not line.startswith("#")]
    if not lines:
        raise ClassMapError(f"{path}: no class names in it")
    keyed = [line.partition(":") for line in lines]
    if all(sep and index.strip().isdigit() for index, sep, _ in keyed):
        names = {int(index): name.strip().strip("'\"") for index, _, name in keyed}
        if sorted(names) != list(range(len(names))):
            raise ClassMapError(f"{path}: class indices must run 0..{len(names) - 1}")
        return tuple(names[i] for i in range(len(names)))
    return tuple(lines)


def vehicle_columns(names: tuple[str, ...], include_motorcycles: bool,
                    class_map: tuple[tuple[str, str], ...] | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Which model classes are vehicles: their indices and skyrelay (COCO) class ids, by
    ``class_map`` when given, else by the names' meaning."""
    if class_map is not None:
        return _mapped_columns(names, class_map)
    columns, ids = [], []
    for i, name in enumerate(names):
        ours = NAME_ALIASES.get(name.strip().lower())
        if ours is None or (ours == "motorcycle" and not include_motorcycles):
            continue
        columns.append(i)
        ids.append(VEHICLE_CLASS_IDS[ours])
    return np.array(columns, np.int64), np.array(ids, np.int64)


def _mapped_columns(names: tuple[str, ...], class_map: tuple[tuple[str, str], ...]
                    ) -> tuple[np.ndarray, np.ndarray]:
    by_name = {name: i for i, name in enumerate(names)}
    columns: dict[int, int] = {}
    for kind, cls in class_map:
        index = int(cls) if cls.isdigit() else by_name.get(cls)
        if index is None or not 0 <= index < len(names):
            raise ClassMapError(f"class map {kind}={cls}: the model has no class {cls!r} (its "
                                f"{len(names)} classes: {list(names)[:12]})")
        if index in columns:
            raise ClassMapError(f"class map: model class {cls!r} is mapped twice")
        columns[index] = VEHICLE_CLASS_IDS[kind]
    order = sorted(columns)
    return np.array(order, np.int64), np.array([columns[i] for i in order], np.int64)
