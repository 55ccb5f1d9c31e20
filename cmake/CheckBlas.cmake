# libtorch (Debian) multiplies matrices through libblas.so.3, an alternative that may point at the
# reference BLAS (about 18x slower) or at OpenBLAS. Refuse to configure with the reference one.
set(_mocha_blas "/usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/libblas.so.3")
if(NOT CMAKE_LIBRARY_ARCHITECTURE)
  set(_mocha_blas "/usr/lib/x86_64-linux-gnu/libblas.so.3")
endif()
if(EXISTS "${_mocha_blas}")
  file(REAL_PATH "${_mocha_blas}" _mocha_blas_real)
  message(STATUS "mocha: libblas.so.3 -> ${_mocha_blas_real}")
  if(NOT _mocha_blas_real MATCHES "openblas|mkl|blis" AND NOT MOCHA_ALLOW_REFERENCE_BLAS)
    message(FATAL_ERROR
      "mocha: libblas.so.3 is the reference BLAS (${_mocha_blas_real}); libtorch would run about 18x slower.\n"
      "Install OpenBLAS:  sudo apt-get install libopenblas0-openmp\n"
      "and select it:     sudo update-alternatives --set libblas.so.3-${CMAKE_LIBRARY_ARCHITECTURE} "
      "/usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/openblas-openmp/libblas.so.3\n"
      "(or configure with -DMOCHA_ALLOW_REFERENCE_BLAS=ON to build anyway).")
  endif()
endif()
