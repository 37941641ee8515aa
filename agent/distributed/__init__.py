"""Scale-out on Ray: evaluation laps as tasks, Ape-X rollout actors, training sweeps.

Ray stays at the edge (DESIGN.md): only this package imports it, lazily, behind the optional
`lanechange[ray]` extra. Nothing in the single-process paths imports this package.
"""
