"""The model backends, apart from any pipeline: the real-image stages (spfactory.photos), the eval
methods and the model package use them; they import nothing from those.

  detectors    open-vocabulary detectors (owlv2, owlvit, grounding-dino), registered as `detector`s
  segmenters   SAM, registered as a `segmenter`
  inpainters   OpenCV, LaMa and Stable Diffusion, registered as `inpainter`s
  hub          where models come from (a save_pretrained folder or a hub id), checked and loaded
  devices      the one `Device` type (auto, cpu, cuda), checked and resolved
  images       decoding image bytes safely into RGB uint8 arrays
  boxes        xyxy boxes: IoU, NMS, merging, conversions

torch, transformers and diffusers are imported inside the functions that use them."""
