"""A model opened for localization: its directory, card, checked options and inference runners.

"Model name or directory -> card -> LocalizerConfig -> runner" is what every user of the
network localizer does first (``msx localize-video``, ``msx servo``, ``msx eval --model``);
:func:`open_localizer` does it once, with the checks and messages in one place. The runner
comes from :mod:`magsuture.nn.export` (imported when a model is opened, so that the rest of
the localizer stays importable without torch).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import DishCalibration
from magsuture.localize.config import LocalizerConfig
from magsuture.localize.pipeline import Localizer, Runner
from magsuture.models_dir import resolve_model_dir

__all__ = ["OpenedLocalizer", "open_localizer"]


@dataclass(frozen=True)
class OpenedLocalizer:
    """What :func:`open_localizer` returns: everything a :class:`Localizer` needs but the dish.

    Attributes
    ----------
    model_dir : Path
    card : magsuture.nn.io.ModelCard
        The model's card (network, input size, training, metrics).
    config : LocalizerConfig
        The options, checked, with the model's input size.
    runner : Runner
        The network on whole dishes (``config.input_size`` square).
    roi_runner : Runner or None
        The network on a region of interest, when ``config.roi_px`` asks for one.
    """

    model_dir: Path
    card: Any
    config: LocalizerConfig
    runner: Runner
    roi_runner: Runner | None = None

    @property
    def description(self) -> str:
        """One line for a person: the model, its size and the backend it runs on."""
        backend = getattr(self.runner, "description", type(self.runner).__name__)
        return f"model {self.model_dir.name} ({self.card.parameters:,} parameters, {self.card.input_size[0]} px) on {backend}"

    def warm_up(self) -> None:
        """Run the network once on a blank input: its first call allocates, and in a loop would look like a stall."""
        size = self.config.input_size
        self.runner(np.zeros((1, 3, size, size), np.float32))

    def localizer(self, dish: DishCalibration, *, rng: np.random.Generator | None = None) -> Localizer:
        """A :class:`Localizer` for one video's dish (the whole-dish runner)."""
        return Localizer(dish, self.runner, self.config, rng=rng)


def open_localizer(
    model: os.PathLike | str | None,
    options: Mapping[str, Any] | None = None,
    *,
    backend: str = "auto",
    threads: int | None = None,
    device: str = "auto",
    source: str = "localizer options",
) -> OpenedLocalizer:
    """Open ``model`` for localization with ``options``.

    Parameters
    ----------
    model : path-like, str or None
        A model directory, or a name under the models folder (None: the default model,
        :func:`magsuture.models_dir.resolve_model_dir`).
    options : mapping, optional
        :class:`LocalizerConfig` keys (a ``--config`` file's contents); ``input_size``
        defaults to the model's and must equal it.
    backend, threads, device
        As :func:`magsuture.nn.export.make_runner`.
    source : str
        Where ``options`` came from, named in errors (a file's path).

    Raises
    ------
    InputError
        No such model, an unknown or ill-typed option (naming it and ``source``), or an
        ``input_size`` the model was not made for.
    """
    from magsuture.nn.export import make_runner
    from magsuture.nn.io import read_model_card

    model_dir = resolve_model_dir(model)
    card = read_model_card(model_dir)
    size = card.input_size[0]
    settings = dict(options or {})
    settings.setdefault("input_size", size)
    config = LocalizerConfig.from_mapping(settings, source=source)
    if config.input_size != size:
        raise InputError(f"{source}: input_size {config.input_size} does not match the model's {size} ({model_dir})")
    runner = make_runner(model_dir, backend=backend, threads=threads, device=device)
    roi_runner = None
    if config.roi_px is not None:
        roi_runner = make_runner(model_dir, backend=backend, threads=threads, device=device, input_size=(config.roi_px, config.roi_px))
    return OpenedLocalizer(model_dir, card, config, runner, roi_runner)
