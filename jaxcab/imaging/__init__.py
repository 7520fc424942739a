"""The instrument and data layer: what turns surface-brightness functions into pixels. It
knows no lens or light profile (the full-frame forward model of mocks is
:mod:`jaxcab.likelihood.simulate`).

- ``grid``: :class:`PixelGrid` (x right, y up, ``image[row=y, column=x]``, frame centred on
  the lens), pixel <-> arcsec, windows, margin extension, supersampled sub-pixel centres.
- ``psf``: :class:`GaussianPSF`; binning + PSF of a (cutout + margin) region as two matrices,
  ``model = K_y @ S @ K_x.T`` (:class:`SeparableBlur`, :func:`blur_operator`); point sources
  integrated exactly over pixels (:func:`point_source_basis`).
- ``pixel_psf``: :class:`PixelPSF` (HST/JWST-like stamps, optionally supersampled): FFT
  convolution (:class:`PixelBlur`) and bilinearly shifted point sources, lenstronomy's
  ``PIXEL`` conventions; ``psf_kernels``: a synthetic HST-like stamp for mocks.
- ``noise``: :class:`NoiseModel` (HST-like defaults), pixel variance, Poisson + background
  noise realisations (vmapped), residual resampling for real data, SNR.
- ``cutouts``: :class:`Cutout` windows, :func:`make_cutouts` (disjoint cutouts around the
  quasar images), validation, stacking for vmap.
"""
