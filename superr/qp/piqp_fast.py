"""The old name of :mod:`superr.qp.piqp` (backend modules are named as their ``qp=`` name).

Kept while ``superr.qp.riccati`` imports ``PiqpBackend`` from here; import it from
:mod:`superr.qp.piqp`.
"""

from .piqp import PiqpBackend

__all__ = ["PiqpBackend"]
