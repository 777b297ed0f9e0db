"""Seeing the fish: its geometry, the URDF of a design and the RViz/Foxglove markers."""
