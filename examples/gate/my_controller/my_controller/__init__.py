"""An example user controller for avo-verify (see :mod:`my_controller.policy`).

Load it as ``my_controller.policy:Policy`` (``package.module:attribute``) or, once the
package is installed, by its registered name ``my-controller``.
"""

from my_controller.policy import Policy

__all__ = ["Policy"]
