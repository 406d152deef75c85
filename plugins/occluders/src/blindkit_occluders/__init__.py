"""blindkit-occluders: procedural occluders (random textured polygons) as an overlay source.

Importing this package registers, through :func:`blindkit.registry.register`:

* ``overlay_source`` ``procedural-occluders``: :class:`ProceduralOccluders`;
* ``class_set`` ``occluders``: :class:`Occluders` (the class ``occluder``).
"""

from blindkit.data import ClassSet
from blindkit.registry import register
from blindkit_occluders.source import TEXTURES, ProceduralOccluders, Texture, occluder

__all__ = ["TEXTURES", "Occluders", "ProceduralOccluders", "Texture", "occluder"]


@register("class_set", "occluders")
class Occluders(ClassSet):
    """The class ``occluder`` of :class:`ProceduralOccluders`."""

    def __init__(self) -> None:
        super().__init__(names=["occluder"], name="occluders")
