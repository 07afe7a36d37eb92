"""reflexviz: run, show and tune a tactile-reactive grasp-adjustment controller."""

__version__ = "0.1.0"
