"""Data in and out: lenstronomy keyword conversion (:mod:`jaxcab.io.lenstronomy`) and FITS
images with their noise maps and PSFs (:mod:`jaxcab.io.fits`, needs astropy)."""
