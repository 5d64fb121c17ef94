"""avo-verify: put reactive collision-avoidance controllers under test and compare them.

The core package holds the model, geometry, scenarios, the batched simulator, the Adaptive
Velocity Obstacle controller and the CLI. Importing it is cheap: solvers are imported only by
the comparators that need them.
"""

__version__ = "0.1.0"
