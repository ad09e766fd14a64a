"""`spfactory build`: the real-image pipeline, turning photos into SP samples, as sources and
stages of the engine. The models the stages run (detectors, segmenters, inpainters) and the image
and box helpers are in spfactory.vision, which imports nothing from here.

Data flow (every item is a `spfactory.core.sample.Sample`):

  source      yields one Sample per input image, without pixels: key = hashed_key(uri),
              meta = {"key", "source": {"kind", "uri"}, "objects": [], "receptacles": [], "extra"}.
  load /      `load` (image_folder, hf_dataset, coco) reads, `download` (laion_parquet) fetches
  download    the image; both decode it (RGB uint8, EXIF-oriented, optionally shrunk to max_side,
              ground truth rescaled with it) into files["orig.jpg"], width, height; bad ones are rejected.
  detect      appends meta["objects"]: {"category", "bbox" (xyxy, pixels of orig.jpg),
              "score", "stage": "detect", "model"}; an image with none is rejected.
  segment     adds "mask" (COCO RLE, dilated) to each object; drops objects whose mask is
              too large; rejects the image when none is left.
  inpaint     fans out: one Sample per removed object (or object group), key =
              hashed_key(image key, object index...), files["jpg"] = the inpainted image,
              files["orig.jpg"] = the original, meta["objects"] = the removed object(s).
  verify      re-detects on files["jpg"]; rejects when the removed category is found again
              where it was; records the verification in each object's "verification".

Ground truth: sources that know the objects (COCO files) put them in
meta["extra"]["ground_truth"] = [{"category", "bbox" (xyxy pixels), "mask" (COCO RLE or
absent)}], with categories already mapped to ours; the weight-free `coco` backends of detect
and segment read them from there.

Model stages check their model exists in `check()` (run once, before any task, in the main
process) and load it in `setup()` (once per worker).

Stages fill in `meta["extra"]` with anything producer-specific; the engine adds `split` and
`provenance` before writing, and the shard writer validates against the sample schema.
"""
