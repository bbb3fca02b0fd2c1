"""The stylization stages: motion edit, correspondence, multi-layer warp, interpretation, propagation, assembly."""
