"""TEXPLORE's model: bagged forests of C4.5 trees (pure Python/numpy, no bus)."""

from services.learner.texplore.model import TexploreModel

__all__ = ["TexploreModel"]
