// Tile rasterizer for 3D Gaussian splatting on the CPU: forward + hand-written backward.
//
// Plain C ABI (loaded with ctypes): no Python headers, no libtorch, no ninja needed.
// Semantics match idol_core/render/reference.py (graphdeco): for each pixel, Gaussians in
// depth order; a pair counts if q = d^T conic d <= 9 and alpha = min(0.99, o exp(-q/2))
// >= 1/255; the pixel stops before the Gaussian that would bring T below 1e-4.
// Channels: F = 4 (rgb + camera z), composited with weights w_i = alpha_i T_i.
//
// Layout: Gaussian g has means2d[2g..], conics[3g..] = (a, b, c) of [[a, b], [b, c]],
// opac[g], feat[4g..], rects[4g..] = inclusive pixel box (x0, y0, x1, y1).
// Binning: tile_gauss[tile_offsets[t] .. tile_offsets[t+1]) lists the Gaussians touching
// tile t, in depth order (a counting sort over the depth-sorted Gaussians).
// Threads: std::thread over tiles (no OpenMP runtime to clash with torch's).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <thread>
#include <vector>

namespace {

constexpr int TILE = 16;
constexpr int NPIX = TILE * TILE;
constexpr int F = 4;
constexpr int NG = 10;  // per-Gaussian gradient slots: mean 2, conic 3, opacity 1, feat 4

template <typename Fn>
void parallel_for(int n, int nthreads, Fn fn) {  // fn(item, thread_id); dynamic schedule
  nthreads = std::max(1, std::min(nthreads, n));
  if (nthreads == 1) {
    for (int i = 0; i < n; ++i) fn(i, 0);
    return;
  }
  std::atomic<int> next(0);
  std::vector<std::thread> pool;
  for (int t = 0; t < nthreads; ++t)
    pool.emplace_back([&, t] {
      for (int i; (i = next.fetch_add(1)) < n;) fn(i, t);
    });
  for (auto& th : pool) th.join();
}

template <typename T>
struct Pair {  // one Gaussian at one pixel
  T q, G, alpha;
};

template <typename T>
inline bool eval_pair(T dx, T dy, T a, T b, T c, T o, Pair<T>& p) {
  p.q = a * dx * dx + T(2) * b * dx * dy + c * dy * dy;
  if (!(p.q <= T(9))) return false;
  p.G = std::exp(T(-0.5) * p.q);
  const T oa = o * p.G;
  p.alpha = oa < T(0.99) ? oa : T(0.99);
  return p.alpha >= T(1.0 / 255.0);
}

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

template <typename T>
void forward(int W, int H, const int32_t* offs, const int32_t* list, const T* mean, const T* con,
             const T* opac, const T* feat, const int32_t* rects, T* out_feat, T* out_T,
             int32_t* out_last, int nthreads) {
  const int ntx = (W + TILE - 1) / TILE, nty = (H + TILE - 1) / TILE;
  parallel_for(ntx * nty, nthreads, [&](int tile, int) {
    const int tx0 = (tile % ntx) * TILE, ty0 = (tile / ntx) * TILE;
    const int tw = std::min(TILE, W - tx0), th = std::min(TILE, H - ty0);
    T Tt[NPIX], acc[NPIX * F];
    int32_t last[NPIX];
    bool done[NPIX];
    std::fill(Tt, Tt + NPIX, T(1));
    std::fill(acc, acc + NPIX * F, T(0));
    std::fill(last, last + NPIX, 0);
    std::fill(done, done + NPIX, false);
    int ndone = 0;
    const int npix = tw * th, begin = offs[tile], end = offs[tile + 1];
    for (int k = begin; k < end && ndone < npix; ++k) {
      const int g = list[k];
      Box bx;
      if (!clip(rects + 4 * g, tx0, ty0, tw, th, bx)) continue;
      const T mx = mean[2 * g], my = mean[2 * g + 1];
      const T a = con[3 * g], b = con[3 * g + 1], c = con[3 * g + 2], o = opac[g];
      const T* f = feat + F * g;
      for (int ly = bx.y0; ly <= bx.y1; ++ly) {
        const T dy = T(ty0 + ly) + T(0.5) - my;
        for (int lx = bx.x0; lx <= bx.x1; ++lx) {
          const int p = ly * TILE + lx;
          if (done[p]) continue;
          Pair<T> pr;
          if (!eval_pair(T(tx0 + lx) + T(0.5) - mx, dy, a, b, c, o, pr)) continue;
          const T tn = Tt[p] * (T(1) - pr.alpha);
          if (tn < T(1e-4)) {
            done[p] = true;
            ++ndone;
            continue;
          }
          const T w = pr.alpha * Tt[p];
          for (int ch = 0; ch < F; ++ch) acc[p * F + ch] += w * f[ch];
          Tt[p] = tn;
          last[p] = k - begin + 1;
        }
      }
    }
    for (int ly = 0; ly < th; ++ly)
      for (int lx = 0; lx < tw; ++lx) {
        const int p = ly * TILE + lx, o = (ty0 + ly) * W + tx0 + lx;
        out_T[o] = Tt[p];
        out_last[o] = last[p];
        for (int ch = 0; ch < F; ++ch) out_feat[o * F + ch] = acc[p * F + ch];
      }
  });
}

// Back to front per pixel: T_i = T_{i+1} / (1 - alpha_i), S = sum_{k>i} f_k w_k, and
// dL/dalpha_i = sum_ch gF (f_i T_i - S / (1 - alpha_i)) - gT T_final / (1 - alpha_i).
template <typename T>
void backward(int W, int H, int N, const int32_t* offs, const int32_t* list, const T* mean,
              const T* con, const T* opac, const T* feat, const int32_t* rects, const T* out_T,
              const int32_t* out_last, const T* g_feat, const T* g_T, T* g_mean, T* g_con,
              T* g_opac, T* g_featn, int nthreads) {
  const int ntx = (W + TILE - 1) / TILE, nty = (H + TILE - 1) / TILE, ntiles = ntx * nty;
  nthreads = std::max(1, std::min(nthreads, ntiles));
  std::vector<T> buf((size_t)nthreads * N * NG, T(0));  // per-thread gradient buffers
  // Static interleaved tile assignment: the summation order is deterministic.
  parallel_for(nthreads, nthreads, [&](int tid, int) {
    T* gb = buf.data() + (size_t)tid * N * NG;
    for (int tile = tid; tile < ntiles; tile += nthreads) {
      const int tx0 = (tile % ntx) * TILE, ty0 = (tile / ntx) * TILE;
      const int tw = std::min(TILE, W - tx0), th = std::min(TILE, H - ty0);
      T Tt[NPIX], Tf[NPIX], S[NPIX * F], gF[NPIX * F], gT[NPIX];
      int32_t last[NPIX];
      int maxlast = 0;
      for (int p = 0; p < NPIX; ++p) last[p] = 0;
      for (int ly = 0; ly < th; ++ly)
        for (int lx = 0; lx < tw; ++lx) {
          const int p = ly * TILE + lx, o = (ty0 + ly) * W + tx0 + lx;
          Tt[p] = Tf[p] = out_T[o];
          last[p] = out_last[o];
          gT[p] = g_T[o];
          maxlast = std::max(maxlast, last[p]);
          for (int ch = 0; ch < F; ++ch) {
            gF[p * F + ch] = g_feat[o * F + ch];
            S[p * F + ch] = T(0);
          }
        }
      const int begin = offs[tile];
      for (int k = maxlast - 1; k >= 0; --k) {
        const int g = list[begin + k];
        Box bx;
        if (!clip(rects + 4 * g, tx0, ty0, tw, th, bx)) continue;
        const T mx = mean[2 * g], my = mean[2 * g + 1];
        const T a = con[3 * g], b = con[3 * g + 1], c = con[3 * g + 2], o = opac[g];
        const T* f = feat + F * g;
        T gm[2] = {0, 0}, gc[3] = {0, 0, 0}, go = 0, gf[F] = {0, 0, 0, 0};
        for (int ly = bx.y0; ly <= bx.y1; ++ly) {
          const T dy = T(ty0 + ly) + T(0.5) - my;
          for (int lx = bx.x0; lx <= bx.x1; ++lx) {
            const int p = ly * TILE + lx;
            if (k >= last[p]) continue;
            const T dx = T(tx0 + lx) + T(0.5) - mx;
            Pair<T> pr;
            if (!eval_pair(dx, dy, a, b, c, o, pr)) continue;
            const T om = T(1) - pr.alpha, ti = Tt[p] / om, w = pr.alpha * ti;
            T dl_da = -gT[p] * Tf[p] / om;
            for (int ch = 0; ch < F; ++ch) {
              dl_da += gF[p * F + ch] * (f[ch] * ti - S[p * F + ch] / om);
              S[p * F + ch] += f[ch] * w;
              gf[ch] += w * gF[p * F + ch];
            }
            Tt[p] = ti;
            if (o * pr.G < T(0.99)) {  // alpha not clamped: d alpha/d(o, G) = (G, o)
              go += dl_da * pr.G;
              const T gq = dl_da * o * T(-0.5) * pr.G;
              gc[0] += gq * dx * dx;
              gc[1] += gq * T(2) * dx * dy;
              gc[2] += gq * dy * dy;
              gm[0] -= gq * T(2) * (a * dx + b * dy);
              gm[1] -= gq * T(2) * (b * dx + c * dy);
            }
          }
        }
        T* dst = gb + (size_t)g * NG;
        dst[0] += gm[0];
        dst[1] += gm[1];
        dst[2] += gc[0];
        dst[3] += gc[1];
        dst[4] += gc[2];
        dst[5] += go;
        for (int ch = 0; ch < F; ++ch) dst[6 + ch] += gf[ch];
      }
    }
  });
  parallel_for(nthreads, nthreads, [&](int tid, int) {  // reduce the thread buffers
    const int g0 = (int)((int64_t)N * tid / nthreads), g1 = (int)((int64_t)N * (tid + 1) / nthreads);
    for (int g = g0; g < g1; ++g) {
      T s[NG] = {0};
      for (int t = 0; t < nthreads; ++t)
        for (int j = 0; j < NG; ++j) s[j] += buf[((size_t)t * N + g) * NG + j];
      g_mean[2 * g] = s[0];
      g_mean[2 * g + 1] = s[1];
      for (int j = 0; j < 3; ++j) g_con[3 * g + j] = s[2 + j];
      g_opac[g] = s[5];
      for (int ch = 0; ch < F; ++ch) g_featn[F * g + ch] = s[6 + ch];
    }
  });
}

}  // namespace

extern "C" {

int idol_raster_abi() { return 1; }

// Counting sort of the depth-ordered Gaussians (order[0..N)) into 16x16 tiles.
// tile_offsets has ntiles + 1 entries; returns the number of entries written.
int64_t idol_raster_bin(int N, int W, int H, const int32_t* order, const int32_t* rects,
                        int32_t* tile_offsets, int32_t* tile_gauss, int64_t capacity) {
  const int ntx = (W + TILE - 1) / TILE, nty = (H + TILE - 1) / TILE, ntiles = ntx * nty;
  std::vector<int64_t> count(ntiles + 1, 0);
  for (int g = 0; g < N; ++g) {
    const int32_t* r = rects + 4 * g;
    if (r[0] > r[2] || r[1] > r[3]) continue;
    for (int ty = r[1] / TILE; ty <= r[3] / TILE; ++ty)
      for (int tx = r[0] / TILE; tx <= r[2] / TILE; ++tx) ++count[ty * ntx + tx + 1];
  }
  for (int t = 0; t < ntiles; ++t) count[t + 1] += count[t];
  if (count[ntiles] > capacity) return -count[ntiles];
  for (int t = 0; t <= ntiles; ++t) tile_offsets[t] = (int32_t)count[t];
  for (int i = 0; i < N; ++i) {
    const int g = order[i];
    const int32_t* r = rects + 4 * g;
    if (r[0] > r[2] || r[1] > r[3]) continue;
    for (int ty = r[1] / TILE; ty <= r[3] / TILE; ++ty)
      for (int tx = r[0] / TILE; tx <= r[2] / TILE; ++tx) tile_gauss[count[ty * ntx + tx]++] = g;
  }
  return tile_offsets[ntiles];
}

#define IDOL_EXPORT(T, SUF)                                                                        \
  void idol_raster_fwd_##SUF(int W, int H, const int32_t* offs, const int32_t* list, const T* m,   \
                             const T* c, const T* o, const T* f, const int32_t* r, T* of, T* ot,   \
                             int32_t* ol, int nt) {                                                \
    forward<T>(W, H, offs, list, m, c, o, f, r, of, ot, ol, nt);                                   \
  }                                                                                                \
  void idol_raster_bwd_##SUF(int W, int H, int N, const int32_t* offs, const int32_t* list,       \
                             const T* m, const T* c, const T* o, const T* f, const int32_t* r,     \
                             const T* ot, const int32_t* ol, const T* gf, const T* gt, T* gm,      \
                             T* gc, T* go, T* gfn, int nt) {                                       \
    backward<T>(W, H, N, offs, list, m, c, o, f, r, ot, ol, gf, gt, gm, gc, go, gfn, nt);         \
  }

IDOL_EXPORT(float, f32)
IDOL_EXPORT(double, f64)

}  // extern "C"
