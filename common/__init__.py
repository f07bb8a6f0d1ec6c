"""What every stage shares (not a stage itself): errors and the command runner, options, files and
locks, resource limits, the version, the camera and point projection, progress, plain data, tables.

Nothing here imports ``datagen``, ``recon`` or ``pipelines``."""
