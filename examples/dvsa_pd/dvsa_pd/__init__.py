"""dvsa_pd: an example of a controller from outside the dvsa project (entry point ``dvsa.controllers``)."""
from .pd import PdController, PdError

__all__ = ["PdController", "PdError"]
