"""`python -m service.batch`: the batch door onto the inference core: photos, folders and
videos to files, no server.

The second door beside the HTTP service, onto the same core (`handtex.runtime`, torch-free,
onnxruntime); it imports the core and its own modules, never the HTTP door (docs/batch.md
says why it keeps this name). `inputs` finds and reads the inputs (and picks a shard of
them), `writers` writes each image's meshes (GLB, OBJ + MTL + texture), texture, overlay and
its /reconstruct JSON, `runner` spreads images over worker processes with a progress bar and
sums up the run (`summary`, with the core's refusals as its reasons); videos go through
`video`, which sequences the core's steps per tracked hand: hands tracked from frame to
frame (`tracking`), smoothed (`smoothing`), their textures accumulated over frames
(`texture_memory`). Conventions are the core's (OpenCV camera, pixels x right y down, UV v
up).
"""
