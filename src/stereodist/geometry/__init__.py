"""Pure geometry on numpy arrays: projection, triangulation, rectification, uncertainty.

Nothing here does I/O, prints or holds state. Shapes are documented per function;
leading dimensions broadcast where stated. Conventions: ``docs/conventions.md``.
"""
