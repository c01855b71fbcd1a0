"""Files in and out: volumes and their formats, frames as EXR/PNG, the spectrum cache, provenance metadata."""
