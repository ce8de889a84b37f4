"""LatentGust flow solver: 2D incompressible Navier–Stokes (vorticity–streamfunction) about an
immersed rigid body on a Cartesian grid, unbounded domain via lattice Green's functions."""

__version__ = "0.1.0"
