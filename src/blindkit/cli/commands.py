"""Every ``blindkit`` sub-command, in one table (the training commands go to LightningCLI).

Each entry names the ``module:function`` under :mod:`blindkit.cli` that parses its options
and runs it; ``data`` and ``experiment`` are groups of their own sub-commands, dispatched by
the same :class:`~blindkit.cli.dispatch.CommandGroup`. A new command is one entry here and
one module under ``cli/``; its library code stays in its own room.
"""

from __future__ import annotations

from blindkit.cli.dispatch import CommandGroup, SubCommand

__all__ = ["COMMANDS", "DATA", "EXPERIMENT"]

_DATA_ACTIONS = {
    "overlay-set": SubCommand(
        "blindkit.cli.data_overlay_set:main", "write a fixed evaluation overlay set"
    ),
    "preview": SubCommand(
        "blindkit.cli.data_preview:main", "write a grid of what a recipe trains on"
    ),
    "carpark": SubCommand(
        "blindkit.cli.data_carpark:main", "render the car-park simulator to disk"
    ),
}

#: ``blindkit data ACTION``: commands that make data.
DATA = CommandGroup(
    "blindkit data",
    "ACTION",
    "action",
    _DATA_ACTIONS,
    help=f"make data: {', '.join(_DATA_ACTIONS)}",
)

_EXPERIMENTS = {
    "quickstart": SubCommand(
        "blindkit.cli.experiment_quickstart:main",
        "the main job: car-blind training on generated data, evaluation, report",
    ),
    "blindness": SubCommand(
        "blindkit.cli.experiment_blindness:main",
        "the ablation of the Siamese objective: baseline and blind variants, held-out scores",
    ),
    "carpark": SubCommand(
        "blindkit.cli.experiment_carpark:main",
        "the paper's car-park localisation tables (cross-floor, cross-run)",
    ),
}

#: ``blindkit experiment NAME``: whole experiment chains (data, training, evaluation, report).
EXPERIMENT = CommandGroup(
    "blindkit experiment",
    "NAME",
    "experiment",
    _EXPERIMENTS,
    help=f"run a whole experiment chain ({', '.join(_EXPERIMENTS)})",
)

#: ``blindkit COMMAND``: the commands besides ``fit``, ``validate``, ``test`` and ``predict``.
COMMANDS = CommandGroup(
    "blindkit",
    "COMMAND",
    "command",
    {
        "plugins": SubCommand(
            "blindkit.cli.plugins:main", "list registered components and their origin"
        ),
        "data": DATA,
        "evaluate": SubCommand(
            "blindkit.cli.evaluate:main", "score blindness of a checkpoint (metrics + report)"
        ),
        "remove": SubCommand(
            "blindkit.cli.remove:main", "decode images through a blind model, no mask"
        ),
        "export": SubCommand(
            "blindkit.cli.export:main",
            "export the encoder or the autoencoder (onnx, pt2, torchscript)",
        ),
        "experiment": EXPERIMENT,
        "recipe": SubCommand("blindkit.cli.recipe:main", "list, show and validate recipes"),
    },
    width=10,
)
