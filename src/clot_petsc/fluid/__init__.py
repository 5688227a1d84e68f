"""Incompressible Navier--Stokes in the channel: operators, boundary data, solvers, stepper."""
