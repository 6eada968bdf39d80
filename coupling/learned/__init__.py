"""A learned predictor (Pi) trained on the world's own traffic and conditioned on the ego
plan: data from the world (``dataset``), what it sees of each car (``features``), its
network in numpy (``model``), its training with PyTorch (``train``, the ``learn`` extra)
and its judgement (``judge``). ``LearnedPredictor`` is the predictor."""

from coupling.learned.predictor import LearnedPredictor

__all__ = ["LearnedPredictor"]
