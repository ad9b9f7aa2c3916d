"""The items: catalogue (labels, sizes, masses), procedural meshes and textures, YCB meshes, the library
that builds and caches them, and the complete item clouds the model sees. No SAPIEN in here."""
