"""Model families and the model contract.

Every family implements `DynamicsModel` and is listed in `ALL_MODELS` (family name -> class),
so one contract test suite runs over every family. What a family offers beyond the contract is
a type it subclasses (`sysid.models.capabilities`: `SmoothedJacobians`, `OnlineWind`,
`OnlinePredictor`). `load_model` reads any saved model folder.
"""

from __future__ import annotations

import os

from sysid.input_lag import apply_input_lag, lag_discretisation
from sysid.models.base import (
    DynamicsModel,
    ModelFileError,
    ModelInputError,
    NotFittedError,
    model_inputs,
    read_model_folder,
)
from sysid.models.capabilities import OnlinePredictor, OnlineWind, SmoothedJacobians
from sysid.models.greybox import GreyBox, GreyBoxParams
from sysid.models.greybox_wind import GreyBoxWind
from sysid.models.hybrid import HybridModel
from sysid.models.linear import Linear
from sysid.models.nn import BansalNN, DeepNN
from sysid.models.nn_adaptive import NNAdaptive

ALL_MODELS: dict[str, type[DynamicsModel]] = {
    cls.name: cls
    for cls in (
        Linear,
        GreyBox,
        BansalNN,
        DeepNN,
        HybridModel,
        GreyBoxWind,
        NNAdaptive,
    )
}


def load_model(path: str | os.PathLike[str]) -> DynamicsModel:
    """Read a model folder written by `DynamicsModel.save`, whatever its family.

    Parameters
    ----------
    path
        A model folder written by `DynamicsModel.save` (holding ``model.json``).

    Raises
    ------
    ModelFileError
        No model.json, an unknown family (the message lists the known ones), or weights whose
        SHA-256 does not match the one recorded.
    """
    record, _ = read_model_folder(path)
    family = record["family"]
    if family not in ALL_MODELS:
        raise ModelFileError(
            f"{os.fspath(path)}/model.json: unknown model family {family!r}; known families "
            f"are {', '.join(ALL_MODELS)}"
        )
    return ALL_MODELS[family].load(path)


__all__ = [
    "ALL_MODELS",
    "BansalNN",
    "DeepNN",
    "DynamicsModel",
    "GreyBox",
    "GreyBoxParams",
    "GreyBoxWind",
    "HybridModel",
    "Linear",
    "ModelFileError",
    "ModelInputError",
    "NNAdaptive",
    "NotFittedError",
    "OnlinePredictor",
    "OnlineWind",
    "SmoothedJacobians",
    "apply_input_lag",
    "lag_discretisation",
    "load_model",
    "model_inputs",
]
