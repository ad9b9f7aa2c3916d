"""SAPIEN 3 packing world: carton box, item catalogue, camera, placement trials, scene generation."""
