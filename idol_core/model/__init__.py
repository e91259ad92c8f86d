"""The IDOL network: encoder, UV-alignment transformer, UV decoder, attribute heads, presets,
checkpoint IO (safetensors + config) and the official-checkpoint key mapping. See docs/MODEL.md."""
from .config import (ConfigError, DecoderConfig, EncoderConfig, HeadsConfig, ModelConfig, TransformerConfig,
                     get_preset, paper_config, paper_shaped_config, tiny_config)
from .heads import AttributeMaps, GaussianAttributes, sample_attributes
from .network import IdolNet, IdolOutput, count_parameters, parameter_report

__all__ = [
    "ConfigError", "DecoderConfig", "EncoderConfig", "HeadsConfig", "ModelConfig", "TransformerConfig",
    "get_preset", "paper_config", "paper_shaped_config", "tiny_config",
    "AttributeMaps", "GaussianAttributes", "sample_attributes",
    "IdolNet", "IdolOutput", "count_parameters", "parameter_report",
]
