"""Model kinds by name: ``MODEL_KINDS[kind] = (config class, model class)``.

To add a model: subclass ``vcnode.models.base.Model`` with ``kind = "<name>"`` and a config
dataclass with ``to_dict``/``from_dict`` (see ``config.py``), then add one line below.
Checkpoints store the kind and rebuild with ``model_cls(config_cls.from_dict(...))``.
"""

from __future__ import annotations

from typing import Any

from vcnode.models.base import Model
from vcnode.models.config import VCNODETIConfig
from vcnode.models.vcnodeti import VCNODETI
from vcnode.models.cnode import CNODE, CNODEConfig
from vcnode.models.cnode_vae import CNODEVAE, CNODEVAEConfig
from vcnode.models.oracle import Oracle, OracleConfig
from vcnode.models.vcnodet import VCNODET, VCNODETConfig

MODEL_KINDS: dict[str, tuple[type[Any], type[Model]]] = {
    "vcnodeti": (VCNODETIConfig, VCNODETI),
    "vcnodet": (VCNODETConfig, VCNODET),
    "cnode": (CNODEConfig, CNODE),
    "cnode_vae": (CNODEVAEConfig, CNODEVAE),
    "oracle": (OracleConfig, Oracle),
}


def build_model(kind: str, config: Any) -> Model:
    """Instantiate model ``kind`` from its config dataclass; unknown kinds raise ``ValueError``."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; known: {sorted(MODEL_KINDS)}")
    return MODEL_KINDS[kind][1](config)


def kind_of(model: Model) -> str:
    """The registry name of a model instance."""
    for name, (_, cls) in MODEL_KINDS.items():
        if type(model) is cls:
            return name
    raise ValueError(f"{type(model).__name__} is not in MODEL_KINDS")
