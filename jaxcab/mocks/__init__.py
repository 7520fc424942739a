"""The paper's mock quads (§3.1, Appendices A and C): lens draws, subhalos, host galaxies,
image configurations, SNR and lensing information.

Modules:

- :mod:`jaxcab.mocks.lens_sampling`: EPL + shear (+ elliptical multipoles) parameters drawn
  from Table tab:mock_params, as small JSON-able records that build the jaxcab lens;
- :mod:`jaxcab.mocks.subhalo`: an NFW subhalo (Diemer & Joyce 2019 c-M relation via
  colossus, theta_10, placement around an image);
- :mod:`jaxcab.mocks.sources`: COSMOS single-Sérsic fits and real HST galaxy stamps
  (interpolated light profile) packaged under ``jaxcab/data/hst_galaxies``;
- :mod:`jaxcab.mocks.configuration`: cross / cusp / fold labels and source positions drawn
  inside the tangential caustic;
- :mod:`jaxcab.mocks.information`: SNR_pix, SNR_arc, the lensing information P_i, P_tot,
  P_min of Appendix A and the source amplitude that reaches a target P_min.
"""
