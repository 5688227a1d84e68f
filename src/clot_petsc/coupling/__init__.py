"""The coupled fluid-structure time step.

* :mod:`.integrator` -- :class:`~.integrator.CoupledIntegrator`: one step of the flow and
  its immersed bodies, in the order of the algorithm;
* :mod:`.schemes`    -- how a body's markers are coupled to the fluid: the default
  implicit coupling and the thesis's explicit one, behind one interface.

Nothing is imported here: a flow-only scene uses the integrator without importing the
immersed-boundary parts that the schemes need.
"""
