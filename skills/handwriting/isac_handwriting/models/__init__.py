"""Learning models of the writing skill (paper Sec. 3.2).

Estimators (scikit-learn style: keyword-only ``__init__``, ``fit`` returns ``self``, learned state ends
in ``_``, ``to_state`` / ``from_state`` for long-term memory):

- :class:`SpatialIsomap` - original ISOMAP, the knowledge model (eq. 1-4)
- :class:`TemporalIsomap` - ISOMAP with temporal neighbours, the latent of the motion model (eq. 5)
- :func:`normalise_unit_square` - embeddings to [0, 1]^2
- :class:`LatentGP` - x = f(t), one GP per latent dimension (eq. 14-20)
- :class:`LatentToJoint` - theta = W Phi(x), RBF regression (eq. 7-13)
- :class:`DMP` - discrete movement primitive, the pattern generator (eq. 22-26)
- :class:`MotionModel`, :class:`KnowledgeModel` - the two pipelines
- :func:`body_reference` - the knowledge model's joint-space reference, from the body's kinematics
"""

from ._dmp import DMP, INTEGRATORS
from ._latent_gp import LatentGP
from ._latent_to_joint import LatentToJoint, reconstruction_error_vs_R
from ._normalise import UnitSquareTransform, normalise_unit_square
from ._reference import body_reference, reference_from_jacobian
from ._spatial_isomap import SpatialIsomap
from ._temporal_isomap import TemporalIsomap
from ._validation import NotFittedError
from .motion import KnowledgeModel, MotionModel

__all__ = [
    "DMP",
    "INTEGRATORS",
    "KnowledgeModel",
    "LatentGP",
    "LatentToJoint",
    "MotionModel",
    "NotFittedError",
    "SpatialIsomap",
    "TemporalIsomap",
    "UnitSquareTransform",
    "body_reference",
    "normalise_unit_square",
    "reconstruction_error_vs_R",
    "reference_from_jacobian",
]
