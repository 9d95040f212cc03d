"""USD I/O: the schema, the library/patches/connectivity/scene stages, UsdSkel, validation.

``names`` spells every prim path and property name; ``stage`` holds the Sdf
authoring helpers and small readers; ``*_io`` write and read one kind of
layer each; ``validate`` checks stages. Nothing here is imported by the
computation packages (actions, motion, patches, connect, compose).
"""
