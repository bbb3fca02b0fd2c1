"""Camera, rasteriser, toon shading and line drawing."""
