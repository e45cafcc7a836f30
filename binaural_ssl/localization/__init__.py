"""
The biomimetic binaural SSL core (Sec. II of the paper), without any ROS dependency.

Gammatone filterbank -> phase-locked spikes -> MSO (ITD) / LSO (ILD) -> Bayesian IC (Eqs. 1-8)
-> channel softmax (Eq. 9) -> MLP (Eq. 10), streamed by ``Localizer``.
"""

from binaural_ssl.localization.localizer import (
    Estimate, localize_array, localize_file, Localizer, LocalizerConfig, summarize_posterior)
from binaural_ssl.localization.model import (
    default_model_path, full_circle_model_path, load_model, SSLModel)

__all__ = ['Estimate', 'Localizer', 'LocalizerConfig', 'SSLModel', 'default_model_path',
           'full_circle_model_path', 'load_model', 'localize_array', 'localize_file',
           'summarize_posterior']
