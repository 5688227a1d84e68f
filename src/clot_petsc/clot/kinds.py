"""The kinds of bead in a clot network (one small module, so that the network's builders
and the topology's classification can both use them without importing each other)."""

#: a massless bead held in equilibrium by its bonds; a boundary bead (an IB marker,
#: moving with the fluid); a bead held by the wall
INTERIOR, BOUNDARY, ANCHOR = 0, 1, 2
KIND_NAMES = {INTERIOR: "interior", BOUNDARY: "boundary", ANCHOR: "anchor"}
