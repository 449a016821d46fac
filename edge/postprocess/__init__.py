"""Post-processing: a collected dataset turned into training data, never touching it.

* :mod:`~.mask` — where the marker is in a sample's image (rig × pose × intrinsics);
* :mod:`~.inpaint` — filling it (``cv2.inpaint`` Telea / Navier–Stokes, this project's
  exemplar fill :mod:`~.exemplar` in the marker's plane :mod:`~.rectify`, PyPatchMatch);
* :mod:`~.augment` — pose-correct augmentation: rotation about the optical axis, zoom
  (camera moved forward, or focal length scaled), brightness / contrast / white balance;
* :mod:`~.pipeline` — one sample → its outputs (pure; the settings recorded);
* :mod:`~.engine` — the batch run over a dataset (all cores or Ray; resumable);
* :mod:`~.exports` and :mod:`~.split` — Cambridge Landmarks, 7-Scenes, COLMAP,
  nerfstudio and kapture exports with a train/test split rule;
* :mod:`~.quality` — PSNR / SSIM inside a mask (the inpainting measurements).

May import the core, :mod:`edge.markers` and :mod:`edge.dataset`.
"""
