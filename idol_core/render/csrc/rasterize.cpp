// Tile rasterizer for 3D Gaussian splatting on the CPU: forward + hand-written backward.
//
// Plain C ABI (loaded with ctypes): no Python headers, no libtorch, no ninja needed.
// Semantics match idol_core/render/reference.py (graphdeco): for each pixel, Gaussians in
// depth order; a pair counts if q = d^T conic d <= 9 and alpha = min(0.99, o exp(-q/2))
// >= 1/255; the pixel stops before the Gaussian that would bring T below 1e-4.
// Channels: F = 4 (rgb + camera z), composited with weights w_i = alpha_i T_i; outputs
// image = rgb + T bg, alpha = 1 - T, depth = z-sum / alpha (0 where alpha <= 1e-6).
//
// Layout: Gaussian g has means2d[2g..], conics[3g..] = (a, b, c) of [[a, b], [b, c]],
// opac[g], colors[3g..], depth[g], rects[4g..] = inclusive pixel box (x0, y0, x1, y1).
// Binning: tile_gauss[tile_offsets[t] .. tile_offsets[t+1]) lists the Gaussians touching
// tile t, in depth order (a counting sort over the depth-sorted Gaussians).
// Threads: std::thread over tiles (parallel.h; no OpenMP runtime to clash with torch's).
#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "parallel.h"

namespace {

constexpr int TILE = 16;
constexpr int NPIX = TILE * TILE;
constexpr int F = 4;
constexpr int NG = 10;  // per-Gaussian gradient slots: mean 2, conic 3, opacity 1, feat 4

using idol::parallel_for;

// ---- 16-byte SIMD lanes via GCC/Clang vector extensions (SSE2 / NEON, no intrinsics) ----
template <typename T>
struct Simd;
template <>
struct Simd<float> {
  typedef float V __attribute__((vector_size(16)));
  typedef int32_t M __attribute__((vector_size(16)));  // lane masks: -1 true, 0 false
  typedef int32_t I;
  static constexpr int W = 4;
  // Cephes expf: |r| <= ln2/2 polynomial, 2^n in the exponent bits (~1 ulp, x in [-87, 88]).
  static inline V exp(V x) {
    x = sel(x < -87.0f, V{} - 87.0f, x);
    x = sel(x > 88.0f, V{} + 88.0f, x);
    const V t = x * 1.44269504088896341f;
    const M n = __builtin_convertvector(t + sel(t < 0.0f, V{} - 0.5f, V{} + 0.5f), M);
    const V nf = __builtin_convertvector(n, V);
    const V r = (x - nf * 0.693359375f) + nf * 2.12194440e-4f;
    V p = V{} + 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    return p * (V)((n + 127) << 23);
  }
  static inline V sel(M m, V a, V b) { return (V)((m & (M)a) | (~m & (M)b)); }
};
template <>
struct Simd<double> {
  typedef double V __attribute__((vector_size(16)));
  typedef int64_t M __attribute__((vector_size(16)));
  typedef int64_t I;
  static constexpr int W = 2;
  static inline V exp(V x) { return V{std::exp(x[0]), std::exp(x[1])}; }
  static inline V sel(M m, V a, V b) { return (V)((m & (M)a) | (~m & (M)b)); }
};

template <typename V, typename T>
inline V vload(const T* p) {
  V v;
  std::memcpy(&v, p, sizeof(V));
  return v;
}
template <typename V, typename T>
inline void vstore(T* p, V v) {
  std::memcpy(p, &v, sizeof(V));
}

template <typename M>
inline bool any(M m) {
  uint64_t u[2];
  std::memcpy(u, &m, sizeof(u));
  return (u[0] | u[1]) != 0;
}

// Conservative q bound of a Gaussian: pairs need q <= 9 and o exp(-q/2) >= 1/255.
inline double q_bound(double o) {
  return std::min(9.0, 2.0 * std::log(std::max(o * 255.0, 1.0))) * (1 + 1e-4) + 1e-4;
}

inline int ifloor(double x) {  // x already clamped to int range
  const int i = (int)x;
  return i - (x < i ? 1 : 0);
}
inline int iceil(double x) {
  const int i = (int)x;
  return i + (x > i ? 1 : 0);
}

// Narrows tile columns [lx0, lx1] to the chord of the ellipse q <= qm on a row at offset
// dy (pixel centre minus mean); false if the row misses it. Set up once per tile entry.
struct Chord {
  double b, c, qm, a, inv_a, xoff;  // xoff = mean_x - 0.5 - tile_x0
  Chord(double a_, double b_, double c_, double o, double xoff_)
      : b(b_), c(c_), qm(q_bound(o)), a(a_), inv_a(a_ > 0 ? 1.0 / a_ : 0.0), xoff(xoff_) {}
  inline bool span(double dy, int& lx0, int& lx1) const {
    if (!(a > 0)) return lx0 <= lx1;
    const double bb = b * dy, disc = bb * bb - a * (c * dy * dy - qm);
    if (disc < 0) return false;
    const double sq = std::sqrt(disc);
    const double lo = xoff + (-bb - sq) * inv_a - 1e-3, hi = xoff + (-bb + sq) * inv_a + 1e-3;
    if (lo > lx0) lx0 = iceil(std::min(lo, 1e9));
    if (hi < lx1) lx1 = ifloor(std::max(hi, -1e9));
    return lx0 <= lx1;
  }
};

struct Box {  // a Gaussian's pixel box clipped to a tile, in tile-local coordinates
  int x0, y0, x1, y1;
};

inline bool clip(const int32_t* r, int tx0, int ty0, int tw, int th, Box& b) {
  b.x0 = std::max(r[0] - tx0, 0);
  b.y0 = std::max(r[1] - ty0, 0);
  b.x1 = std::min(r[2] - tx0, tw - 1);
  b.y1 = std::min(r[3] - ty0, th - 1);
  return b.x0 <= b.x1 && b.y0 <= b.y1;
}

// W pixels of one row against one Gaussian. Forward and backward use this same code, so
// they make identical skip decisions. by = 2 b dy, cy = c dy^2, dx = pixel x - mean x.
template <typename T>
struct Lanes {
  using S = Simd<T>;
  typename S::V q, G, oa, alpha;
  typename S::M hit, unclamped;  // hit: q <= 9, alpha >= 1/255, inside the box
  inline Lanes(T a, T by, T cy, T o, typename S::V dx, typename S::M inbox) {
    q = (a * dx + by) * dx + cy;
    G = S::exp(T(-0.5) * q);
    oa = o * G;
    unclamped = oa < T(0.99);
    alpha = S::sel(unclamped, oa, typename S::V{} + T(0.99));
    hit = inbox & (q <= T(9)) & (alpha >= T(1.0 / 255.0));
  }
};

template <typename T>
struct LaneConst {  // lane index vectors {0, 1, ...}
  typename Simd<T>::V f;
  typename Simd<T>::M i;
  LaneConst() {
    for (int l = 0; l < Simd<T>::W; ++l) {
      f[l] = T(l);
      i[l] = l;
    }
  }
};

constexpr double ALPHA_EPS = 1e-6;  // depth is normalised only where alpha > this

// Tile state is structure-of-arrays over the 16 x 16 pixels; each row is processed in
// SIMD lanes with masks (branch-free), the per-pixel early stop kept as a lane mask.
template <typename T>
void forward(int W, int H, const int32_t* offs, const int32_t* list, const T* mean, const T* con,
             const T* opac, const T* col, const T* dep, const int32_t* rects, const T* bg,
             T* out_img, T* out_alpha, T* out_depth, T* out_T, int32_t* out_last, int nthreads) {
  using S = Simd<T>;
  using V = typename S::V;
  using M = typename S::M;
  using I = typename S::I;
  constexpr int LW = S::W;
  if (W <= 0 || H <= 0) return;
  const int ntx = (W + TILE - 1) / TILE, nty = (H + TILE - 1) / TILE;
  const LaneConst<T> lane;
  parallel_for(ntx * nty, nthreads, [&](int tile) {
    const int tx0 = (tile % ntx) * TILE, ty0 = (tile / ntx) * TILE;
    const int tw = std::min(TILE, W - tx0), th = std::min(TILE, H - ty0);
    alignas(64) T Tt[NPIX], acc[F][NPIX];
    alignas(64) I alive[NPIX], last[NPIX];  // alive: -1 until the pixel stops
    int row_alive[TILE];
    for (int p = 0; p < NPIX; ++p) {
      Tt[p] = T(1);
      for (int ch = 0; ch < F; ++ch) acc[ch][p] = T(0);
      last[p] = 0;
      alive[p] = -1;
    }
    for (int ly = 0; ly < TILE; ++ly) row_alive[ly] = ly < th ? tw : 0;
    int n_alive = tw * th;
    const int begin = offs[tile], end = offs[tile + 1];
    for (int k = begin; k < end && n_alive > 0; ++k) {
      const int64_t g = list[k];  // 64-bit strides (3 g, 4 g)
      Box bx;
      if (!clip(rects + 4 * g, tx0, ty0, tw, th, bx)) continue;
      const T a = con[3 * g], b = con[3 * g + 1], c = con[3 * g + 2], o = opac[g];
      const T f[F] = {col[3 * g], col[3 * g + 1], col[3 * g + 2], dep[g]};
      const T dx0 = T(tx0) + T(0.5) - mean[2 * g];
      const I kk = k - begin + 1;
      const Chord chord(a, b, c, o, double(mean[2 * g]) - 0.5 - tx0);
      for (int ly = bx.y0; ly <= bx.y1; ++ly) {
        if (row_alive[ly] == 0) continue;
        const T dy = T(ty0 + ly) + T(0.5) - mean[2 * g + 1];
        int x0 = bx.x0, x1 = bx.x1;
        if (!chord.span(dy, x0, x1)) continue;
        const T by = T(2) * b * dy, cy = c * dy * dy;
        M nterm = M{};
        for (int lx = x0 / LW * LW; lx <= x1; lx += LW) {
          const int p = ly * TILE + lx;
          const M live = vload<M>(alive + p);
          if (!any(live)) continue;
          const M li = lane.i + lx;
          const Lanes<T> e(a, by, cy, o, lane.f + (dx0 + T(lx)), (li >= x0) & (li <= x1));
          const M ok = e.hit & live;
          const V tcur = vload<V>(Tt + p), tn = tcur * (T(1) - e.alpha);
          const M term = ok & (tn < T(1e-4));  // stop before this Gaussian
          const M use = ok & ~term;
          const V w = S::sel(use, e.alpha * tcur, V{});
          for (int ch = 0; ch < F; ++ch) vstore(acc[ch] + p, vload<V>(acc[ch] + p) + w * f[ch]);
          vstore(Tt + p, S::sel(use, tn, tcur));
          vstore(last + p, (use & kk) | (~use & vload<M>(last + p)));
          vstore(alive + p, live & ~term);
          nterm -= term;
        }
        int nt = 0;
        for (int l = 0; l < LW; ++l) nt += (int)nterm[l];
        row_alive[ly] -= nt;
        n_alive -= nt;
      }
    }
    for (int ly = 0; ly < th; ++ly)
      for (int lx = 0; lx < tw; ++lx) {
        const int p = ly * TILE + lx;
        const int64_t o = (int64_t)(ty0 + ly) * W + tx0 + lx;  // 64-bit: W * H * 3 may exceed 2^31
        const T t = Tt[p], al = T(1) - t;
        out_T[o] = t;
        out_last[o] = (int32_t)last[p];
        out_alpha[o] = al;
        for (int ch = 0; ch < 3; ++ch) out_img[o * 3 + ch] = acc[ch][p] + t * bg[ch];
        out_depth[o] = al > T(ALPHA_EPS) ? acc[3][p] / al : T(0);
      }
  });
}

// Back to front per pixel: T_i = T_{i+1} / (1 - alpha_i), S = sum_{k>i} f_k w_k, and
// dL/dalpha_i = sum_ch gF (f_i T_i - S / (1 - alpha_i)) - gT T_final / (1 - alpha_i).
// Per-Gaussian sums are kept per lane (acc[slot]) and reduced once per tile entry.
template <typename T>
void backward(int W, int H, int N, const int32_t* offs, const int32_t* list, const T* mean,
              const T* con, const T* opac, const T* col, const T* dep, const int32_t* rects,
              const T* bg, const T* out_depth, const T* out_T, const int32_t* out_last,
              const T* g_img, const T* g_alpha, const T* g_depth, T* g_mean, T* g_con,
              T* g_opac, T* g_col, T* g_dep, int nthreads) {
  using S = Simd<T>;
  using V = typename S::V;
  using M = typename S::M;
  using I = typename S::I;
  constexpr int LW = S::W;
  if (W <= 0 || H <= 0 || N < 0) return;
  const int ntx = (W + TILE - 1) / TILE, nty = (H + TILE - 1) / TILE, ntiles = ntx * nty;
  // Tiles go to `slots` (tile % slots), each with its own gradient buffer, summed in slot
  // order at the end: deterministic whichever thread runs a slot; threads take slots
  // dynamically. Slots are capped so the buffers stay below ~256 MB.
  nthreads = std::max(1, std::min(nthreads, ntiles));
  const size_t per_slot = (size_t)std::max(N, 1) * NG * sizeof(T);
  const int slots = (int)std::max<size_t>(1, std::min<size_t>(
      std::min(4 * nthreads, ntiles), ((size_t)256 << 20) / per_slot));
  std::vector<T> buf((size_t)slots * N * NG, T(0));
  const LaneConst<T> lane;
  parallel_for(slots, nthreads, [&](int slot) {
    T* gb = buf.data() + (size_t)slot * N * NG;
    for (int tile = slot; tile < ntiles; tile += slots) {
      const int tx0 = (tile % ntx) * TILE, ty0 = (tile / ntx) * TILE;
      const int tw = std::min(TILE, W - tx0), th = std::min(TILE, H - ty0);
      alignas(64) T Tt[NPIX], Tf[NPIX], gT[NPIX], Sb[F][NPIX], gF[F][NPIX];
      alignas(64) I last[NPIX];
      int maxlast = 0, row_last[TILE];
      for (int p = 0; p < NPIX; ++p) {
        Tt[p] = Tf[p] = T(1);
        gT[p] = T(0);
        last[p] = 0;
        for (int ch = 0; ch < F; ++ch) Sb[ch][p] = gF[ch][p] = T(0);
      }
      for (int ly = 0; ly < TILE; ++ly) row_last[ly] = 0;
      for (int ly = 0; ly < th; ++ly)
        for (int lx = 0; lx < tw; ++lx) {
          const int p = ly * TILE + lx;
          const int64_t o = (int64_t)(ty0 + ly) * W + tx0 + lx;
          const T t = out_T[o], al = T(1) - t;
          Tt[p] = Tf[p] = t;
          last[p] = out_last[o];
          maxlast = std::max(maxlast, (int)last[p]);
          row_last[ly] = std::max(row_last[ly], (int)last[p]);
          // Chain through image = F_rgb + T bg, alpha = 1 - T, depth = F_z / (1 - T).
          // A null gradient pointer means zeros.
          T gt = g_alpha ? -g_alpha[o] : T(0);
          for (int ch = 0; g_img && ch < 3; ++ch) {
            gF[ch][p] = g_img[o * 3 + ch];
            gt += g_img[o * 3 + ch] * bg[ch];
          }
          if (g_depth && al > T(ALPHA_EPS)) {
            gF[3][p] = g_depth[o] / al;
            gt += g_depth[o] * out_depth[o] / al;
          }
          gT[p] = gt;
        }
      const int begin = offs[tile];
      for (int k = maxlast - 1; k >= 0; --k) {
        const int64_t g = list[begin + k];
        Box bx;
        if (!clip(rects + 4 * g, tx0, ty0, tw, th, bx)) continue;
        const T a = con[3 * g], b = con[3 * g + 1], c = con[3 * g + 2], o = opac[g];
        const T f[F] = {col[3 * g], col[3 * g + 1], col[3 * g + 2], dep[g]};
        const T dx0 = T(tx0) + T(0.5) - mean[2 * g];
        const Chord chord(a, b, c, o, double(mean[2 * g]) - 0.5 - tx0);
        V acc[NG];
        for (int j = 0; j < NG; ++j) acc[j] = V{};
        bool touched = false;
        for (int ly = bx.y0; ly <= bx.y1; ++ly) {
          if (k >= row_last[ly]) continue;
          const T dy = T(ty0 + ly) + T(0.5) - mean[2 * g + 1];
          int x0 = bx.x0, x1 = bx.x1;
          if (!chord.span(dy, x0, x1)) continue;
          touched = true;
          const T by = T(2) * b * dy, cy = c * dy * dy;
          for (int lx = x0 / LW * LW; lx <= x1; lx += LW) {
            const int p = ly * TILE + lx;
            const M before = vload<M>(last + p) > (I)k;  // pixels that reached entry k
            if (!any(before)) continue;
            const M li = lane.i + lx;
            const V dx = lane.f + (dx0 + T(lx));
            const Lanes<T> e(a, by, cy, o, dx, (li >= x0) & (li <= x1));
            const M ok = e.hit & before;
            const V tcur = vload<V>(Tt + p), inv_om = T(1) / (T(1) - e.alpha);
            const V ti = tcur * inv_om, w = e.alpha * ti;
            V dl_da = -vload<V>(gT + p) * vload<V>(Tf + p) * inv_om;
            const V wm = S::sel(ok, w, V{});
            for (int ch = 0; ch < F; ++ch) {
              const V gfc = vload<V>(gF[ch] + p), sc = vload<V>(Sb[ch] + p);
              dl_da += gfc * (f[ch] * ti - sc * inv_om);
              vstore(Sb[ch] + p, sc + wm * f[ch]);
              acc[6 + ch] += wm * gfc;
            }
            vstore(Tt + p, S::sel(ok, ti, tcur));
            // alpha not clamped at 0.99: d alpha / d(o, G) = (G, o); dG/dq = -G/2
            const V gal = S::sel(ok & e.unclamped, dl_da, V{});
            acc[5] += gal * e.G;
            const V gq = gal * (o * T(-0.5)) * e.G;
            acc[2] += gq * dx * dx;
            acc[3] += gq * T(2) * dx * dy;
            acc[4] += gq * (dy * dy);
            acc[0] -= gq * T(2) * (a * dx + b * dy);
            acc[1] -= gq * T(2) * (b * dx + c * dy);
          }
        }
        if (!touched) continue;
        T* dst = gb + (size_t)g * NG;
        for (int j = 0; j < NG; ++j) {
          T sum = T(0);
          for (int l = 0; l < LW; ++l) sum += acc[j][l];
          dst[j] += sum;
        }
      }
    }
  });
  const int nchunks = (N + 4095) / 4096;
  parallel_for(nchunks, nthreads, [&](int ci) {  // reduce the slot buffers
    const int64_t g0 = (int64_t)ci * 4096, g1 = std::min<int64_t>(N, g0 + 4096);
    for (int64_t g = g0; g < g1; ++g) {
      T s[NG] = {0};
      for (int t = 0; t < slots; ++t)
        for (int j = 0; j < NG; ++j) s[j] += buf[((size_t)t * N + g) * NG + j];
      g_mean[2 * g] = s[0];
      g_mean[2 * g + 1] = s[1];
      for (int j = 0; j < 3; ++j) g_con[3 * g + j] = s[2 + j];
      g_opac[g] = s[5];
      for (int ch = 0; ch < 3; ++ch) g_col[3 * g + ch] = s[6 + ch];
      g_dep[g] = s[9];
    }
  });
}

// Tiles [tx0, tx1] x [ty0, ty1] of a pixel box clamped to the W x H image; false if it is
// empty or outside (a box from anywhere never indexes outside the tile grid).
inline bool tile_span(const int32_t* r, int W, int H, int& tx0, int& ty0, int& tx1, int& ty1) {
  const int x0 = std::max(r[0], 0), y0 = std::max(r[1], 0);
  const int x1 = std::min(r[2], W - 1), y1 = std::min(r[3], H - 1);
  if (x0 > x1 || y0 > y1) return false;
  tx0 = x0 / TILE; ty0 = y0 / TILE; tx1 = x1 / TILE; ty1 = y1 / TILE;
  return true;
}

}  // namespace

extern "C" {

int idol_raster_abi() { return 4; }

// Number of tile entries the boxes produce (to size the id buffer); -1 for a bad size.
int64_t idol_raster_bin_count(int N, int W, int H, const int32_t* rects) {
  if (N < 0 || W <= 0 || H <= 0) return -1;
  int64_t m = 0;
  for (int64_t g = 0; g < N; ++g) {
    int tx0, ty0, tx1, ty1;
    if (!tile_span(rects + 4 * g, W, H, tx0, ty0, tx1, ty1)) continue;
    m += (int64_t)(tx1 - tx0 + 1) * (ty1 - ty0 + 1);
  }
  return m;
}

}  // extern "C"

namespace {
// Depth sort (stable: ties by index) of the visible Gaussians, then a counting sort into
// 16x16 tiles: tile_gauss[tile_offsets[t] .. tile_offsets[t+1]) is tile t in depth order.
template <typename T>
int64_t bin(int N, int W, int H, const T* depth, const int32_t* rects, int32_t* tile_offsets,
            int32_t* tile_gauss, int64_t capacity) {
  if (N < 0 || W <= 0 || H <= 0) return INT64_MIN;
  const int64_t ntx = (W + TILE - 1) / TILE, nty = (H + TILE - 1) / TILE, ntiles = ntx * nty;
  std::vector<int32_t> order;
  order.reserve(N);
  std::vector<int64_t> count(ntiles + 1, 0);
  for (int64_t g = 0; g < N; ++g) {
    int tx0, ty0, tx1, ty1;
    if (!tile_span(rects + 4 * g, W, H, tx0, ty0, tx1, ty1)) continue;
    order.push_back((int32_t)g);
    for (int64_t ty = ty0; ty <= ty1; ++ty)
      for (int64_t tx = tx0; tx <= tx1; ++tx) ++count[ty * ntx + tx + 1];
  }
  for (int64_t t = 0; t < ntiles; ++t) count[t + 1] += count[t];
  // The ids must fit the caller's buffer and the int32 offsets: refuse before writing.
  if (count[ntiles] > capacity || count[ntiles] > INT32_MAX) return -count[ntiles];
  std::stable_sort(order.begin(), order.end(),
                   [depth](int32_t i, int32_t j) { return depth[i] < depth[j]; });
  for (int64_t t = 0; t <= ntiles; ++t) tile_offsets[t] = (int32_t)count[t];
  for (const int32_t g : order) {
    int tx0, ty0, tx1, ty1;
    tile_span(rects + 4 * (int64_t)g, W, H, tx0, ty0, tx1, ty1);
    for (int64_t ty = ty0; ty <= ty1; ++ty)
      for (int64_t tx = tx0; tx <= tx1; ++tx) tile_gauss[count[ty * ntx + tx]++] = g;
  }
  return tile_offsets[ntiles];
}

template <typename T>
int64_t count_nonfinite(const T* x, int64_t n) {
  int64_t bad = 0;
  for (int64_t i = 0; i < n; ++i) bad += std::isfinite(x[i]) ? 0 : 1;
  return bad;
}
}  // namespace

extern "C" {

// C ABI: no C++ exception may cross it (a failed allocation would abort the process), so
// each entry point catches them: bin returns INT64_MIN, fwd / bwd return 1 (0 = done).
#define IDOL_EXPORT(T, SUF)                                                                       \
  int64_t idol_raster_bin_##SUF(int N, int W, int H, const T* d, const int32_t* r, int32_t* offs, \
                                int32_t* ids, int64_t cap) {                                      \
    try {                                                                                         \
      return bin<T>(N, W, H, d, r, offs, ids, cap);                                               \
    } catch (...) {                                                                               \
      return INT64_MIN;                                                                           \
    }                                                                                             \
  }                                                                                               \
  int64_t idol_count_nonfinite_##SUF(const T* x, int64_t n) { return count_nonfinite<T>(x, n); }  \
  int idol_raster_fwd_##SUF(int W, int H, const int32_t* offs, const int32_t* list, const T* m,   \
                            const T* c, const T* o, const T* col, const T* dep, const int32_t* r,  \
                            const T* bg, T* img, T* al, T* de, T* ot, int32_t* ol, int nt) {       \
    try {                                                                                         \
      forward<T>(W, H, offs, list, m, c, o, col, dep, r, bg, img, al, de, ot, ol, nt);            \
    } catch (...) {                                                                               \
      return 1;                                                                                   \
    }                                                                                             \
    return 0;                                                                                     \
  }                                                                                               \
  int idol_raster_bwd_##SUF(int W, int H, int N, const int32_t* offs, const int32_t* list,       \
                            const T* m, const T* c, const T* o, const T* col, const T* dep,       \
                            const int32_t* r, const T* bg, const T* de, const T* ot,              \
                            const int32_t* ol, const T* gi, const T* ga, const T* gd, T* gm,      \
                            T* gc, T* go, T* gcol, T* gdep, int nt) {                             \
    try {                                                                                         \
      backward<T>(W, H, N, offs, list, m, c, o, col, dep, r, bg, de, ot, ol, gi, ga, gd, gm, gc,  \
                  go, gcol, gdep, nt);                                                            \
    } catch (...) {                                                                               \
      return 1;                                                                                   \
    }                                                                                             \
    return 0;                                                                                     \
  }

IDOL_EXPORT(float, f32)
IDOL_EXPORT(double, f64)

}  // extern "C"
