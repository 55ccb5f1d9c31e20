// Configure-time check (cmake/FindOneDNNForMocha.cmake): oneDNN's C++ header compiles and its
// CPU engine links.
#include <oneapi/dnnl/dnnl.hpp>

int main() {
  dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine.get_kind() == dnnl::engine::kind::cpu ? 0 : 1;
}
