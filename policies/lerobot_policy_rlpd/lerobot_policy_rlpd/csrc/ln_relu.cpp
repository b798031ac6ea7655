// Fused per-member LayerNorm + affine + ReLU of the critic ensemble, forward and backward, for the CPU.
//
// Why a hand-written kernel: in the RLPD update the GEMMs run at their roofline and most of the time goes to the
// elementwise passes over the (E, B, H) activations. One pass per row keeps the row in L1 while it is normalised,
// scaled, shifted and rectified: 1.33x the float32 eager update; inside a compiled graph inductor's code is as fast
// (docs/rlpd.md, "the fused LayerNorm + ReLU kernel"). The backward recomputes the normalised row from the saved input, mean
// and 1/std. All arithmetic is float32; inputs and outputs may be bfloat16 (round to nearest even, as torch).
#include <torch/extension.h>
#include <ATen/Parallel.h>
#include <cmath>
#include <cstring>

// bf16 <-> f32 by bits (round to nearest even), so that the loops vectorise.
static inline float bf2f(uint16_t v) { uint32_t u = uint32_t(v) << 16; float f; std::memcpy(&f, &u, 4); return f; }
static inline uint16_t f2bf(float f) {
  uint32_t u; std::memcpy(&u, &f, 4);
  if ((u & 0x7fffffffu) > 0x7f800000u) return uint16_t((u >> 16) | 0x40);  // NaN stays NaN
  return uint16_t((u + 0x7fffu + ((u >> 16) & 1u)) >> 16);
}

template <typename TIn>
static inline void load_row(const TIn* x, const float* lb, float* z, int64_t H);
template <>
inline void load_row<float>(const float* x, const float* lb, float* z, int64_t H) {
#pragma omp simd
  for (int64_t h = 0; h < H; ++h) z[h] = x[h] + lb[h];
}
template <>
inline void load_row<uint16_t>(const uint16_t* x, const float* lb, float* z, int64_t H) {
#pragma omp simd
  for (int64_t h = 0; h < H; ++h) z[h] = bf2f(x[h]) + lb[h];
}

// y = relu(LN(x + lin_bias) * w + b) per (member, row), with mean and 1/std; with a head (wh, bh), the last
// hidden layer: q = y . wh + bh per row instead of y (y never leaves L1).
template <typename TIn, typename TOut>
static void fwd_kernel(const TIn* x, const float* lb, const float* w, const float* b, TOut* y, float* mean,
                       float* rstd, int64_t E, int64_t B, int64_t H, double eps, const float* wh = nullptr,
                       const float* bh = nullptr, float* q = nullptr) {
  at::parallel_for(0, E * B, 16, [&](int64_t lo, int64_t hi) {
    std::vector<float> zbuf(H);
    float* z = zbuf.data();
    for (int64_t r = lo; r < hi; ++r) {
      const int64_t e = r / B;
      load_row<TIn>(x + r * H, lb + e * H, z, H);
      float s = 0.f;
#pragma omp simd reduction(+ : s)
      for (int64_t h = 0; h < H; ++h) s += z[h];
      const float m = s / H;
      float v = 0.f;
#pragma omp simd reduction(+ : v)
      for (int64_t h = 0; h < H; ++h) { const float d = z[h] - m; v += d * d; }
      const float rs = 1.f / std::sqrt(v / H + float(eps));
      mean[r] = m; rstd[r] = rs;
      const float* we = w + e * H; const float* be = b + e * H;
      if (wh != nullptr) {
        const float* whe = wh + e * H;
        float acc = 0.f;
#pragma omp simd reduction(+ : acc)
        for (int64_t h = 0; h < H; ++h) {
          const float o = (z[h] - m) * rs * we[h] + be[h];
          acc += (o < 0.f ? 0.f : o) * whe[h];
        }
        q[r] = acc + bh[e];
        continue;
      }
      TOut* yr = y + r * H;
#pragma omp simd
      for (int64_t h = 0; h < H; ++h) {
        float o = (z[h] - m) * rs * we[h] + be[h];
        o = o < 0.f ? 0.f : o;  // as torch's ReLU: NaN stays NaN
        if constexpr (std::is_same_v<TOut, float>) yr[h] = o; else yr[h] = f2bf(o);
      }
    }
  });
}

template <typename T>
static inline float ld(const T* p, int64_t i) { if constexpr (std::is_same_v<T, float>) return p[i]; else return bf2f(p[i]); }

// Gradients of fwd_kernel's y (or, with a head, of q: dq per row, and d wh, d bh): dx (x's dtype), d lin_bias,
// dw, db (per member, summed over rows).
template <typename TIn, typename TG>
static void bwd_kernel(const TG* dy, const TIn* x, const float* lb, const float* w, const float* b, const float* mean,
                       const float* rstd, TIn* dx, float* dlb, float* dw, float* db, int64_t E, int64_t B,
                       int64_t H, bool need_params, const float* wh = nullptr, float* dwh = nullptr,
                       float* dbh = nullptr) {
  at::parallel_for(0, E, 1, [&](int64_t elo, int64_t ehi) {
    std::vector<float> buf(3 * H);
    float *zh = buf.data(), *g = buf.data() + H, *gz = buf.data() + 2 * H;
    for (int64_t e = elo; e < ehi; ++e) {
      const float* we = w + e * H; const float* be = b + e * H; const float* lbe = lb + e * H;
      float* dlbe = dlb + e * H; float* dwe = dw + e * H; float* dbe = db + e * H;
      const float* whe = wh != nullptr ? wh + e * H : nullptr;
      float* dwhe = wh != nullptr ? dwh + e * H : nullptr;
      std::fill(dlbe, dlbe + H, 0.f);
      if (need_params) { std::fill(dwe, dwe + H, 0.f); std::fill(dbe, dbe + H, 0.f); }
      if (whe != nullptr && need_params) { std::fill(dwhe, dwhe + H, 0.f); dbh[e] = 0.f; }
      for (int64_t i = 0; i < B; ++i) {
        const int64_t r = e * B + i;
        const float m = mean[r], rs = rstd[r];
        const TIn* xr = x + r * H;
        float s1 = 0.f, s2 = 0.f;
        if (whe != nullptr) {  // dy = dq * wh, masked by the ReLU; d wh += dq * y
          const float dq = ld(dy, r);
          if (need_params) dbh[e] += dq;
#pragma omp simd reduction(+ : s1, s2)
          for (int64_t h = 0; h < H; ++h) {
            const float zhat = (ld(xr, h) + lbe[h] - m) * rs;
            const float o = zhat * we[h] + be[h];
            const float gg = o <= 0.f ? 0.f : dq * whe[h];  // torch: a NaN passes
            zh[h] = zhat; g[h] = gg;
            const float q = gg * we[h];
            gz[h] = q; s1 += q; s2 += q * zhat;
          }
          if (need_params) {  // its own loop: a condition inside the one above keeps it from vectorising
#pragma omp simd
            for (int64_t h = 0; h < H; ++h) {
              const float o = zh[h] * we[h] + be[h];
              dwhe[h] += o <= 0.f ? 0.f : dq * o;
            }
          }
        } else {
          const TG* dyr = dy + r * H;
#pragma omp simd reduction(+ : s1, s2)
          for (int64_t h = 0; h < H; ++h) {
            const float zhat = (ld(xr, h) + lbe[h] - m) * rs;
            const float o = zhat * we[h] + be[h];
            const float gg = o <= 0.f ? 0.f : ld(dyr, h);
            zh[h] = zhat; g[h] = gg;
            const float q = gg * we[h];
            gz[h] = q; s1 += q; s2 += q * zhat;
          }
        }
        const float a1 = s1 / H, a2 = s2 / H;
        TIn* dxr = dx + r * H;
#pragma omp simd
        for (int64_t h = 0; h < H; ++h) {
          const float d = rs * (gz[h] - a1 - zh[h] * a2);
          dlbe[h] += d;
          if constexpr (std::is_same_v<TIn, float>) dxr[h] = d; else dxr[h] = f2bf(d);
        }
        if (need_params) {
#pragma omp simd
          for (int64_t h = 0; h < H; ++h) { dwe[h] += g[h] * zh[h]; dbe[h] += g[h]; }
        }
      }
    }
  });
}

std::vector<torch::Tensor> ln_relu_fwd(torch::Tensor x, torch::Tensor lb, torch::Tensor w, torch::Tensor b,
                                       double eps, bool out_bf16) {
  TORCH_CHECK(x.dim() == 3 && x.is_contiguous(), "x: (E, B, H) contiguous");
  const int64_t E = x.size(0), B = x.size(1), H = x.size(2);
  TORCH_CHECK(lb.numel() == E * H && w.numel() == E * H && b.numel() == E * H, "params: (E, 1, H)");
  auto lbc = lb.contiguous(), wc = w.contiguous(), bc = b.contiguous();
  auto y = torch::empty({E, B, H}, x.options().dtype(out_bf16 ? torch::kBFloat16 : torch::kFloat32));
  auto mean = torch::empty({E, B}, x.options().dtype(torch::kFloat32));
  auto rstd = torch::empty({E, B}, x.options().dtype(torch::kFloat32));
  const float *plb = lbc.data_ptr<float>(), *pw = wc.data_ptr<float>(), *pb = bc.data_ptr<float>();
  float *pm = mean.data_ptr<float>(), *pr = rstd.data_ptr<float>();
  const bool in_bf16 = x.scalar_type() == torch::kBFloat16;
  TORCH_CHECK(in_bf16 || x.scalar_type() == torch::kFloat32, "x: float32 or bfloat16");
  auto xi = reinterpret_cast<const uint16_t*>(x.data_ptr());
  auto xf = reinterpret_cast<const float*>(x.data_ptr());
  auto yi = reinterpret_cast<uint16_t*>(y.data_ptr());
  auto yf = reinterpret_cast<float*>(y.data_ptr());
  if (in_bf16 && out_bf16) fwd_kernel(xi, plb, pw, pb, yi, pm, pr, E, B, H, eps);
  else if (in_bf16) fwd_kernel(xi, plb, pw, pb, yf, pm, pr, E, B, H, eps);
  else if (out_bf16) fwd_kernel(xf, plb, pw, pb, yi, pm, pr, E, B, H, eps);
  else fwd_kernel(xf, plb, pw, pb, yf, pm, pr, E, B, H, eps);
  return {y, mean, rstd};
}

static void check_saved(const torch::Tensor& x, const torch::Tensor& lb, const torch::Tensor& w,
                        const torch::Tensor& b, const torch::Tensor& mean, const torch::Tensor& rstd) {
  TORCH_CHECK(x.dim() == 3, "x: (E, B, H)");
  const int64_t E = x.size(0), B = x.size(1), H = x.size(2);
  TORCH_CHECK(lb.numel() == E * H && w.numel() == E * H && b.numel() == E * H, "params: (E, 1, H)");
  TORCH_CHECK(mean.numel() == E * B && rstd.numel() == E * B && mean.is_contiguous() && rstd.is_contiguous(),
              "mean, rstd: (E, B) contiguous");
}

std::vector<torch::Tensor> ln_relu_bwd(torch::Tensor dy, torch::Tensor x, torch::Tensor lb, torch::Tensor w,
                                       torch::Tensor b, torch::Tensor mean, torch::Tensor rstd, bool need_params) {
  check_saved(x, lb, w, b, mean, rstd);
  TORCH_CHECK(dy.sizes() == x.sizes(), "dy: the shape of x");
  const int64_t E = x.size(0), B = x.size(1), H = x.size(2);
  auto dyc = dy.contiguous(), xc = x.contiguous();
  auto lbc = lb.contiguous(), wc = w.contiguous(), bc = b.contiguous();
  auto dx = torch::empty_like(xc);
  auto f32 = x.options().dtype(torch::kFloat32);
  auto dlb = torch::empty({E, 1, H}, f32), dw = torch::zeros({E, 1, H}, f32), db = torch::zeros({E, 1, H}, f32);
  const bool in_bf16 = xc.scalar_type() == torch::kBFloat16, g_bf16 = dyc.scalar_type() == torch::kBFloat16;
  const float *plb = lbc.data_ptr<float>(), *pw = wc.data_ptr<float>(), *pb = bc.data_ptr<float>();
  const float *pm = mean.data_ptr<float>(), *pr = rstd.data_ptr<float>();
  float *pdlb = dlb.data_ptr<float>(), *pdw = dw.data_ptr<float>(), *pdb = db.data_ptr<float>();
  auto gi = reinterpret_cast<const uint16_t*>(dyc.data_ptr()); auto gf = reinterpret_cast<const float*>(dyc.data_ptr());
  auto xi = reinterpret_cast<const uint16_t*>(xc.data_ptr()); auto xf = reinterpret_cast<const float*>(xc.data_ptr());
  auto dxi = reinterpret_cast<uint16_t*>(dx.data_ptr()); auto dxf = reinterpret_cast<float*>(dx.data_ptr());
  if (in_bf16 && g_bf16) bwd_kernel(gi, xi, plb, pw, pb, pm, pr, dxi, pdlb, pdw, pdb, E, B, H, need_params);
  else if (in_bf16) bwd_kernel(gf, xi, plb, pw, pb, pm, pr, dxi, pdlb, pdw, pdb, E, B, H, need_params);
  else if (g_bf16) bwd_kernel(gi, xf, plb, pw, pb, pm, pr, dxf, pdlb, pdw, pdb, E, B, H, need_params);
  else bwd_kernel(gf, xf, plb, pw, pb, pm, pr, dxf, pdlb, pdw, pdb, E, B, H, need_params);
  return {dx, dlb, dw, db};
}

std::vector<torch::Tensor> ln_relu_head_fwd(torch::Tensor x, torch::Tensor lb, torch::Tensor w, torch::Tensor b,
                                            torch::Tensor wh, torch::Tensor bh, double eps) {
  TORCH_CHECK(x.dim() == 3 && x.is_contiguous(), "x: (E, B, H) contiguous");
  const int64_t E = x.size(0), B = x.size(1), H = x.size(2);
  TORCH_CHECK(lb.numel() == E * H && w.numel() == E * H && b.numel() == E * H, "params: (E, 1, H)");
  TORCH_CHECK(wh.numel() == E * H && bh.numel() == E, "head: (E, H, 1) weight, (E, 1, 1) bias");
  auto lbc = lb.contiguous(), wc = w.contiguous(), bc = b.contiguous(), whc = wh.contiguous(), bhc = bh.contiguous();
  auto f32 = x.options().dtype(torch::kFloat32);
  auto q = torch::empty({E, B}, f32), mean = torch::empty({E, B}, f32), rstd = torch::empty({E, B}, f32);
  const float *plb = lbc.data_ptr<float>(), *pw = wc.data_ptr<float>(), *pb = bc.data_ptr<float>();
  const float *pwh = whc.data_ptr<float>(), *pbh = bhc.data_ptr<float>();
  float *pq = q.data_ptr<float>(), *pm = mean.data_ptr<float>(), *pr = rstd.data_ptr<float>();
  if (x.scalar_type() == torch::kBFloat16)
    fwd_kernel(reinterpret_cast<const uint16_t*>(x.data_ptr()), plb, pw, pb, static_cast<float*>(nullptr), pm, pr,
               E, B, H, eps, pwh, pbh, pq);
  else
    fwd_kernel(x.data_ptr<float>(), plb, pw, pb, static_cast<float*>(nullptr), pm, pr, E, B, H, eps, pwh, pbh, pq);
  return {q, mean, rstd};
}

std::vector<torch::Tensor> ln_relu_head_bwd(torch::Tensor dq, torch::Tensor x, torch::Tensor lb, torch::Tensor w,
                                            torch::Tensor b, torch::Tensor wh, torch::Tensor mean, torch::Tensor rstd,
                                            bool need_params) {
  check_saved(x, lb, w, b, mean, rstd);
  TORCH_CHECK(wh.numel() == x.size(0) * x.size(2) && dq.numel() == x.size(0) * x.size(1), "head: (E, H, 1), dq: (E, B)");
  const int64_t E = x.size(0), B = x.size(1), H = x.size(2);
  auto dqc = dq.contiguous().to(torch::kFloat32), xc = x.contiguous();
  auto lbc = lb.contiguous(), wc = w.contiguous(), bc = b.contiguous(), whc = wh.contiguous();
  auto dx = torch::empty_like(xc);
  auto f32 = x.options().dtype(torch::kFloat32);
  auto dlb = torch::empty({E, 1, H}, f32), dw = torch::zeros({E, 1, H}, f32), db = torch::zeros({E, 1, H}, f32);
  auto dwh = torch::zeros({E, H, 1}, f32), dbh = torch::zeros({E, 1, 1}, f32);
  const float *plb = lbc.data_ptr<float>(), *pw = wc.data_ptr<float>(), *pb = bc.data_ptr<float>();
  const float *pwh = whc.data_ptr<float>(), *pm = mean.data_ptr<float>(), *pr = rstd.data_ptr<float>();
  const float* pdq = dqc.data_ptr<float>();
  float *pdlb = dlb.data_ptr<float>(), *pdw = dw.data_ptr<float>(), *pdb = db.data_ptr<float>();
  float *pdwh = dwh.data_ptr<float>(), *pdbh = dbh.data_ptr<float>();
  if (xc.scalar_type() == torch::kBFloat16)
    bwd_kernel(pdq, reinterpret_cast<const uint16_t*>(xc.data_ptr()), plb, pw, pb, pm, pr,
               reinterpret_cast<uint16_t*>(dx.data_ptr()), pdlb, pdw, pdb, E, B, H, need_params, pwh, pdwh, pdbh);
  else
    bwd_kernel(pdq, xc.data_ptr<float>(), plb, pw, pb, pm, pr, dx.data_ptr<float>(), pdlb, pdw, pdb, E, B, H,
               need_params, pwh, pdwh, pdbh);
  return {dx, dlb, dw, db, dwh, dbh};
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("fwd", &ln_relu_fwd);
  m.def("bwd", &ln_relu_bwd);
  m.def("head_fwd", &ln_relu_head_fwd);
  m.def("head_bwd", &ln_relu_head_bwd);
}
