#pragma once
// oneDNN's matmul (Debian's libdnnl 2.6, PyTorch's CPU backend) as the peer of the
// dense-layer kernels, on the same shapes and memory layouts: Y (out x n) = W (out x in)
// X (in x n), row-major and feature-major. Favourable to the peer: in bf16 it gets its
// operands already converted (our kernels convert inside the timing), and it adds no bias
// (oneDNN 2.6 runs a per-row bias, as a bias or as a binary post-op, and a transposed
// output on its reference implementation, 1000x slower). Outputs are fp32. Debian builds
// oneDNN on OpenMP, so its thread count is set with omp_set_num_threads.

#include "bench/support/measure.hpp"

#include <omp.h>
#include <oneapi/dnnl/dnnl.hpp>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

namespace mas::bench {

enum class PeerType { kF32, kBf16 };

// C (M x N) = A (M x K) B (K x N) [relu], C row-major, A and B row-major ("ab") or read
// from their transpose's storage ("ba").
struct MatmulShape {
  int64_t m, k, n;
  bool a_transposed, b_transposed, relu;
};

class OnednnMatmul {
 public:
  OnednnMatmul(const MatmulShape& s, PeerType type)
      : engine_(dnnl::engine::kind::cpu, 0), stream_(engine_) {
    using dt = dnnl::memory::data_type;
    using tag = dnnl::memory::format_tag;
    const dt in_type = type == PeerType::kBf16 ? dt::bf16 : dt::f32;
    const dnnl::memory::desc a({s.m, s.k}, in_type, s.a_transposed ? tag::ba : tag::ab);
    const dnnl::memory::desc b({s.k, s.n}, in_type, s.b_transposed ? tag::ba : tag::ab);
    const dnnl::memory::desc c({s.m, s.n}, dt::f32, tag::ab);
    dnnl::primitive_attr attr;
    if (s.relu) {
      dnnl::post_ops ops;
      ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, 0.0f, 0.0f);
      attr.set_post_ops(ops);
    }
    const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(a, b, c), attr, engine_);
    implementation_ = pd.impl_info_str();
    matmul_ = dnnl::matmul(pd);
    args_[DNNL_ARG_SRC] = dnnl::memory(pd.src_desc(), engine_);
    args_[DNNL_ARG_WEIGHTS] = dnnl::memory(pd.weights_desc(), engine_);
    args_[DNNL_ARG_DST] = dnnl::memory(pd.dst_desc(), engine_);
    for (auto& [arg, mem] : args_) {  // small finite values in every buffer
      auto* bytes = static_cast<uint16_t*>(mem.get_data_handle());
      const std::size_t halves = mem.get_desc().get_size() / 2;
      for (std::size_t i = 0; i < halves; ++i)
        bytes[i] = (i & 1) ? 0x3c00 : 0;
    }
  }

  // oneDNN's name for the implementation it chose, e.g. "brg:avx512_core_amx_bf16".
  const std::string& implementation() const { return implementation_; }

  void operator()() {
    matmul_.execute(stream_, args_);
    stream_.wait();
  }

 private:
  dnnl::engine engine_;
  dnnl::stream stream_;
  dnnl::matmul matmul_;
  std::unordered_map<int, dnnl::memory> args_;
  std::string implementation_;
};

// Best seconds per call of the given matmuls run in turn on `threads` OpenMP threads. A
// matmul on oneDNN's reference implementation is refused: it is no peer.
inline double onednn_seconds(const std::vector<MatmulShape>& shapes, PeerType type, int threads) {
  omp_set_num_threads(threads);
  std::vector<OnednnMatmul> matmuls;
  for (const MatmulShape& s : shapes) {
    matmuls.emplace_back(s, type);
    if (matmuls.back().implementation().rfind("ref", 0) == 0)
      throw std::runtime_error("oneDNN runs this matmul on " + matmuls.back().implementation());
  }
  return seconds_per_call(
      [&] {
        for (OnednnMatmul& m : matmuls)
          m();
      },
      0.1, 5);
}

}  // namespace mas::bench
