"""Class sets: the target classes c in C that a network is made blind to.

A :class:`ClassSet` names classes by name, by dataset id, or by group (``vehicles`` = car,
truck, bus, motorcycle), and is resolved against a dataset's own categories. Names compare
case-insensitively with ``_``/``-`` read as spaces, so ``fire-hydrant`` finds COCO's
``fire hydrant``. Registered class sets ship for the paper's classes and for common groups::

    data:
      init_args:
        class_set: {class_path: vehicles}
        # or: {class_path: classes, init_args: {names: [car, truck], groups: [animals]}}

Example:
    >>> cats = {1: "person", 3: "car", 8: "truck", 44: "bottle"}
    >>> ClassSet(names=["car"], groups=["people"]).resolve(cats)
    {1: 'person', 3: 'car'}
    >>> Vehicles().resolve(cats, strict=False)
    {3: 'car', 8: 'truck'}
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from blindkit.data.errors import ClassSetError
from blindkit.registry import REGISTRY, register

__all__ = [
    "GROUPS",
    "Animals",
    "Car",
    "ClassSet",
    "Cow",
    "Cutlery",
    "FireHydrant",
    "Fork",
    "People",
    "Person",
    "Vehicles",
    "normalise_name",
]

#: Named groups of COCO class names.
GROUPS: dict[str, tuple[str, ...]] = {
    "vehicles": ("car", "truck", "bus", "motorcycle"),
    "people": ("person",),
    "animals": (
        "bird",
        "cat",
        "dog",
        "horse",
        "sheep",
        "cow",
        "elephant",
        "bear",
        "zebra",
        "giraffe",
    ),
    "cutlery": ("fork", "knife", "spoon"),
    "street furniture": ("traffic light", "fire hydrant", "stop sign", "parking meter", "bench"),
}


def normalise_name(name: str) -> str:
    """Lower case, ``_``/``-`` as spaces, single spaces: ``Fire_Hydrant`` -> ``fire hydrant``."""
    return " ".join(name.replace("_", " ").replace("-", " ").lower().split())


@register("class_set", "classes")
class ClassSet:
    """A set of target classes, resolved against a dataset's categories.

    Args:
        names: class names (``"car"``, ``"fire hydrant"``).
        ids: dataset category ids.
        groups: names of :data:`GROUPS` (``"vehicles"``); their members join ``names``.
        name: a label for reports and manifests; defaults to the members joined by ``+``.

    Raises:
        ClassSetError: the set is empty or names an unknown group.
    """

    def __init__(
        self,
        names: Sequence[str] = (),
        ids: Sequence[int] = (),
        groups: Sequence[str] = (),
        name: str | None = None,
    ) -> None:
        members = [str(n) for n in names]
        self._explicit = {normalise_name(n) for n in members}
        for g in groups:
            key = normalise_name(g)
            if key not in GROUPS:
                raise ClassSetError(
                    f"unknown class group {g!r}; groups are {', '.join(sorted(GROUPS))}"
                )
            members += [m for m in GROUPS[key] if m not in members]
        self.names: tuple[str, ...] = tuple(dict.fromkeys(members))
        self.ids: tuple[int, ...] = tuple(int(i) for i in ids)
        self.groups: tuple[str, ...] = tuple(groups)
        if not self.names and not self.ids:
            raise ClassSetError("a class set needs at least one name, id or group")
        label = "+".join([*self.names, *(f"#{i}" for i in self.ids)])
        self.name = name or label

    def __repr__(self) -> str:
        return f"ClassSet(name={self.name!r}, names={list(self.names)}, ids={list(self.ids)})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ClassSet) and (self.names, self.ids) == (other.names, other.ids)

    def __hash__(self) -> int:
        return hash((self.names, self.ids))

    def matches(self, class_name: str) -> bool:
        """Whether a class name is in the set (by name; ids need :meth:`resolve`)."""
        return normalise_name(class_name) in {normalise_name(n) for n in self.names}

    def missing(self, found: Iterable[str]) -> list[str]:
        """The explicitly named classes (not group members) absent from ``found`` names."""
        have = {normalise_name(n) for n in found}
        return [n for n in self.names if normalise_name(n) in self._explicit - have]

    def resolve(
        self, categories: Mapping[int, str], source: str = "dataset", strict: bool = True
    ) -> dict[int, str]:
        """The categories of the set, as ``{id: dataset name}``.

        Args:
            categories: the dataset's categories, ``{id: name}``.
            source: how to name the dataset in errors (its file).
            strict: every name and id given explicitly must exist (members of a group may be
                absent: a group need not be complete in every dataset); otherwise missing ones
                are ignored.

        Raises:
            ClassSetError: a name or id is unknown (when ``strict``; the message lists the
                dataset's categories), or nothing of the set is in the dataset.
        """
        by_name: dict[str, list[int]] = {}
        for cid, cname in categories.items():
            by_name.setdefault(normalise_name(cname), []).append(cid)
        out: dict[int, str] = {}
        missing: list[str] = []
        for n in self.names:
            ids = by_name.get(normalise_name(n))
            if ids is None and normalise_name(n) in self._explicit:
                missing.append(repr(n))
            for cid in ids or ():
                out[cid] = categories[cid]
        for cid in self.ids:
            if cid in categories:
                out[cid] = categories[cid]
            else:
                missing.append(f"id {cid}")
        listing = ", ".join(f"{v} ({k})" for k, v in sorted(categories.items())) or "(none)"
        if missing and strict:
            raise ClassSetError(
                f"{source}: class set {self.name!r}: unknown {', '.join(missing)}; "
                f"the categories are: {listing}"
            )
        if not out:
            raise ClassSetError(
                f"{source}: class set {self.name!r} matches none of the categories: {listing}"
            )
        return dict(sorted(out.items()))


def _preset(
    cls_name: str, key: str, doc: str, names: Sequence[str] = (), groups: Sequence[str] = ()
) -> type[ClassSet]:
    """The registered, argument-free :class:`ClassSet` subclass of one shipped preset.

    Args:
        cls_name: the class's name in this module (``blindkit.data.class_sets.<cls_name>``).
        key: the registered name (``class_path: <key>``), also the set's ``name``.
        doc: the class's docstring.
        names: the set's COCO class names.
        groups: the set's :data:`GROUPS`.
    """

    def __init__(self: ClassSet) -> None:
        ClassSet.__init__(self, names=list(names), groups=list(groups), name=key)

    cls = type(
        cls_name, (ClassSet,), {"__init__": __init__, "__doc__": doc, "__module__": __name__}
    )
    cls.__qualname__ = cls_name
    __init__.__qualname__ = f"{cls_name}.__init__"
    return register("class_set", key)(cls)


# The shipped presets: class name, registered name, docstring, names or groups.
Car = _preset("Car", "car", "COCO ``car`` (the paper's car-park distractor).", ["car"])
Person = _preset("Person", "person", "COCO ``person``.", ["person"])
FireHydrant = _preset("FireHydrant", "fire-hydrant", "COCO ``fire hydrant``.", ["fire hydrant"])
Cow = _preset("Cow", "cow", "COCO ``cow``.", ["cow"])
Fork = _preset("Fork", "fork", "COCO ``fork``.", ["fork"])
Vehicles = _preset(
    "Vehicles",
    "vehicles",
    "The ``vehicles`` group: car, truck, bus, motorcycle.",
    groups=["vehicles"],
)
People = _preset("People", "people", "The ``people`` group (COCO ``person``).", groups=["people"])
Animals = _preset(
    "Animals", "animals", "The ``animals`` group: COCO's ten animal classes.", groups=["animals"]
)
Cutlery = _preset(
    "Cutlery", "cutlery", "The ``cutlery`` group: fork, knife, spoon.", groups=["cutlery"]
)


REGISTRY.declare_base("class_set", ClassSet)  # checked when each class set is registered
