"""The pipelines jobs run, each its stages in order and the validation of its spec, run by
``pipeline.stage.run_stages``: the stereo chain (``stereo``) and the mosaic of finished
DEMs (``mosaic``); and the report of finished stereo jobs (``report``). See
docs/architecture.md, Layers and Stages."""
