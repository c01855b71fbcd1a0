"""The renderer: camera and shear-warp factorization, spectrum, resampling methods, modes, warp, one frame."""
