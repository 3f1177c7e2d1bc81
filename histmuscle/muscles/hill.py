"""``hill``: elastic-tendon, pennated Hill-type MTU with DeGroote-Fregly (2016) curves."""

from histmuscle.muscles.base import MuscleModel
from histmuscle.muscles.registry import register


@register("hill")
class Hill(MuscleModel):
    """Hill-type MTU (DeGroote-Fregly 2016 curves, elastic tendon), no history effects."""

    collocation = True
