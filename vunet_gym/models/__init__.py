"""The learned models: SNet, DNet, the VUNet rollout, GONet and the paper's baselines.

Images inside the nets are float NCHW in [-1, 1]; twists are [v m/s, omega rad/s].
"""

from vunet_gym.models.baselines import (
    DNET_VARIANTS,
    SNET_VARIANTS,
    DepthThresholdClassifier,
    OpticalFlowExtrapolation,
    SNetVariant,
    build_dnet_variant,
)
from vunet_gym.models.dnet import DNet, DNetParts
from vunet_gym.models.floornet import FloorNetModel
from vunet_gym.models.gonet import GONetFeatures, GONetModel
from vunet_gym.models.snet import SNet
from vunet_gym.models.vunet import VUNetModel

__all__ = [
    "DNET_VARIANTS",
    "SNET_VARIANTS",
    "DNet",
    "DNetParts",
    "DepthThresholdClassifier",
    "FloorNetModel",
    "GONetFeatures",
    "GONetModel",
    "OpticalFlowExtrapolation",
    "SNet",
    "SNetVariant",
    "VUNetModel",
    "build_dnet_variant",
]
