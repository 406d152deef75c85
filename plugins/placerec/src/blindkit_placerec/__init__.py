"""blindkit-placerec: visual place recognition on a frozen (blind) blindkit encoder.

Importing this package registers, through :func:`blindkit.registry.register`:

* ``downstream_task`` ``place-recognition``: :class:`PlaceRecognitionTask`;
* ``datamodule`` ``carpark-places``: :class:`PlaceDataModule`.

blindkit imports it before parsing any recipe, because ``pyproject.toml`` declares it in
the ``blindkit.plugins`` entry-point group.
"""

from blindkit_placerec.data import PlaceDataModule, PlacePairs, PlaceQueries
from blindkit_placerec.heads import DescriptorHead, PooledLatent
from blindkit_placerec.losses import place_info_nce
from blindkit_placerec.metrics import RetrievalResult, recall_at_k
from blindkit_placerec.task import PlaceRecognitionTask

__all__ = [
    "DescriptorHead",
    "PlaceDataModule",
    "PlacePairs",
    "PlaceQueries",
    "PlaceRecognitionTask",
    "PooledLatent",
    "RetrievalResult",
    "place_info_nce",
    "recall_at_k",
]
