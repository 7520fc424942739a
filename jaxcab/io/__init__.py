"""Data in and out: lenstronomy keyword conversion (:mod:`jaxcab.io.lenstronomy`), FITS
images, noise maps, PSFs and whole observations (:mod:`jaxcab.io.fits`, needs astropy), and
COOLEST export/import of macromodel fits (:mod:`jaxcab.io.coolest`, needs ``coolest``)."""
