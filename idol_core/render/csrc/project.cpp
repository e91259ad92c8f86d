// EWA projection of 3D Gaussians (graphdeco semantics) with a hand-written backward.
// Mirrors idol_core/render/projection.py exactly (float64 inside, T in/out):
//   p = R m + t, u = fx x/z + cx, v = fy y/z + cy
//   J = [[jfx/z, 0, -jfx tx], [0, jfy/z, -jfy ty]] / with tx = clamp(x/z, +-limx) / z
//   A = J R Rq(q) diag(s), cov = A A^T, (a, b, c) = cov + 0.3 I, det0 / det before / after
//   o' = o sqrt(max(2.5e-5, det0 / det)) if antialias, conic = (c, -b, a) / det
// cam[] layout: R (9, row-major), t (3), fx, fy, cx, cy, jfx, jfy, limx, limy, near, far, W, H.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "parallel.h"

namespace {

constexpr double DIL = 0.3, AA_MIN = 0.000025, MAX_SCALE = 1e3, Q_MAX = 9.0;

constexpr int CHUNK = 2048;

template <typename Fn>
void parallel_chunks(int n, int nthreads, Fn fn) {  // fn(begin, end) over chunks of CHUNK
  idol::parallel_for((n + CHUNK - 1) / CHUNK, nthreads,
                     [&](int i) { fn(i * CHUNK, std::min(n, (i + 1) * CHUNK)); });
}

struct Fwd {  // everything the backward needs, recomputed per Gaussian
  bool valid;
  double x, y, z, txz, tyz, clx, cly;  // clx/cly: 1 if the Jacobian clamp is inactive
  double qn[4], qnorm, Rq[9], s[3], sok[3], J[6], M[6], A[6];
  double a, b, c, det0, det, ratio, sq;  // a, c are dilated; ratio = det0 / det
  bool aa_active;
  double u, v, opac;
};

inline void quat_mat(const double* q, double* m) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  m[0] = 1 - 2 * (y * y + z * z); m[1] = 2 * (x * y - w * z); m[2] = 2 * (x * z + w * y);
  m[3] = 2 * (x * y + w * z); m[4] = 1 - 2 * (x * x + z * z); m[5] = 2 * (y * z - w * x);
  m[6] = 2 * (x * z - w * y); m[7] = 2 * (y * z + w * x); m[8] = 1 - 2 * (x * x + y * y);
}

template <typename T>
void forward_one(int64_t g, const T* means, const T* quats, const T* scales, const T* opac,
                 const double* cam, bool aa, Fwd& f) {
  const double* R = cam;
  const double m[3] = {(double)means[3 * g], (double)means[3 * g + 1], (double)means[3 * g + 2]};
  f.x = R[0] * m[0] + R[1] * m[1] + R[2] * m[2] + cam[9];
  f.y = R[3] * m[0] + R[4] * m[1] + R[5] * m[2] + cam[10];
  f.z = R[6] * m[0] + R[7] * m[1] + R[8] * m[2] + cam[11];
  f.valid = f.z > cam[20] && f.z < cam[21];
  const double z = f.valid ? f.z : 1.0;
  f.u = cam[12] * f.x / z + cam[14];
  f.v = cam[13] * f.y / z + cam[15];
  const double jfx = cam[16], jfy = cam[17], limx = cam[18], limy = cam[19];
  const double rx = f.x / z, ry = f.y / z;
  f.txz = std::min(limx, std::max(-limx, rx));
  f.tyz = std::min(limy, std::max(-limy, ry));
  f.clx = (rx >= -limx && rx <= limx) ? 1.0 : 0.0;
  f.cly = (ry >= -limy && ry <= limy) ? 1.0 : 0.0;
  const double J[6] = {jfx / z, 0.0, -jfx * f.txz / z, 0.0, jfy / z, -jfy * f.tyz / z};
  for (int i = 0; i < 6; ++i) f.J[i] = J[i];
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j)
      f.M[3 * i + j] = J[3 * i] * R[j] + J[3 * i + 1] * R[3 + j] + J[3 * i + 2] * R[6 + j];
  double q[4] = {(double)quats[4 * g], (double)quats[4 * g + 1], (double)quats[4 * g + 2],
                 (double)quats[4 * g + 3]};
  f.qnorm = std::max(1e-12, std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]));
  for (int i = 0; i < 4; ++i) f.qn[i] = q[i] / f.qnorm;
  quat_mat(f.qn, f.Rq);
  for (int j = 0; j < 3; ++j) {
    const double s = (double)scales[3 * g + j];
    f.s[j] = std::min(MAX_SCALE, std::max(-MAX_SCALE, s));
    f.sok[j] = (s >= -MAX_SCALE && s <= MAX_SCALE) ? 1.0 : 0.0;
  }
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j)
      f.A[3 * i + j] = (f.M[3 * i] * f.Rq[j] + f.M[3 * i + 1] * f.Rq[3 + j] +
                        f.M[3 * i + 2] * f.Rq[6 + j]) * f.s[j];
  const double* A = f.A;
  const double a = A[0] * A[0] + A[1] * A[1] + A[2] * A[2];
  const double b = A[0] * A[3] + A[1] * A[4] + A[2] * A[5];
  const double c = A[3] * A[3] + A[4] * A[4] + A[5] * A[5];
  f.det0 = a * c - b * b;
  f.a = a + DIL;
  f.b = b;
  f.c = c + DIL;
  f.det = f.a * f.c - b * b;
  f.valid = f.valid && f.det > 0;
  if (!f.valid) f.det = 1.0;
  f.opac = (double)opac[g];
  f.ratio = f.det0 / f.det;
  f.aa_active = aa && f.ratio > AA_MIN;
  f.sq = aa ? std::sqrt(std::max(AA_MIN, f.ratio)) : 1.0;
  f.opac *= f.sq;
  f.valid = f.valid && f.opac >= 1.0 / 255.0;
}

template <typename T>
void project_fwd(int N, const T* means, const T* quats, const T* scales, const T* opac,
                 const double* cam, int aa, T* means2d, T* conics, T* opac_out, T* depth,
                 int32_t* rects, int nthreads) {
  const int W = (int)cam[22], H = (int)cam[23];
  parallel_chunks(N, nthreads, [&](int g0, int g1) {
    for (int64_t g = g0; g < g1; ++g) {  // 64-bit strides (4 g)
      Fwd f;
      forward_one(g, means, quats, scales, opac, cam, aa != 0, f);
      means2d[2 * g] = (T)f.u;
      means2d[2 * g + 1] = (T)f.v;
      conics[3 * g] = (T)(f.c / f.det);
      conics[3 * g + 1] = (T)(-f.b / f.det);
      conics[3 * g + 2] = (T)(f.a / f.det);
      opac_out[g] = (T)f.opac;
      depth[g] = (T)f.z;
      int32_t* r = rects + 4 * g;
      bool ok = f.valid;
      if (ok) {  // exact pixel box of q <= min(9, 2 ln(255 o')), as projection.py
        const double qmax = std::min(Q_MAX, 2 * std::log(std::max(f.opac * 255.0, 1.0)));
        const double ex = std::sqrt(qmax * f.a) * (1 + 1e-5) + 1e-3;
        const double ey = std::sqrt(qmax * f.c) * (1 + 1e-5) + 1e-3;
        const double uc = std::min(1e7, std::max(-1e7, f.u));
        const double vc = std::min(1e7, std::max(-1e7, f.v));
        const double x0 = std::min((double)W, std::max(0.0, std::ceil(uc - ex - 0.5)));
        const double x1 = std::min(W - 1.0, std::max(-1.0, std::floor(uc + ex - 0.5)));
        const double y0 = std::min((double)H, std::max(0.0, std::ceil(vc - ey - 0.5)));
        const double y1 = std::min(H - 1.0, std::max(-1.0, std::floor(vc + ey - 0.5)));
        ok = x0 <= x1 && y0 <= y1;
        r[0] = (int32_t)x0; r[1] = (int32_t)y0; r[2] = (int32_t)x1; r[3] = (int32_t)y1;
      }
      if (!ok) { r[0] = 1; r[1] = 1; r[2] = 0; r[3] = 0; }
    }
  });
}

template <typename T>
void project_bwd(int N, const T* means, const T* quats, const T* scales, const T* opac,
                 const double* cam, int aa, const int32_t* rects, const T* g_m2d, const T* g_con,
                 const T* g_op, const T* g_dep, T* g_means, T* g_quats, T* g_scales, T* g_opac,
                 int nthreads) {
  parallel_chunks(N, nthreads, [&](int g0, int g1) {
    for (int64_t g = g0; g < g1; ++g) {
      const int32_t* r = rects + 4 * g;
      T* gm = g_means + 3 * g; T* gq = g_quats + 4 * g; T* gs = g_scales + 3 * g;
      if (r[0] > r[2] || r[1] > r[3]) {  // culled: no pixel saw it
        for (int i = 0; i < 3; ++i) gm[i] = gs[i] = 0;
        for (int i = 0; i < 4; ++i) gq[i] = 0;
        g_opac[g] = 0;
        continue;
      }
      Fwd f;
      forward_one(g, means, quats, scales, opac, cam, aa != 0, f);
      const double* R = cam;
      const double z = f.z, fx = cam[12], fy = cam[13], jfx = cam[16], jfy = cam[17];
      // A null gradient pointer means zeros.
      const double gu = g_m2d ? g_m2d[2 * g] : 0.0, gv = g_m2d ? g_m2d[2 * g + 1] : 0.0;
      const double gop = g_op ? g_op[g] : 0.0;
      const double gca = g_con ? g_con[3 * g] : 0.0, gcb = g_con ? g_con[3 * g + 1] : 0.0;
      const double gcc = g_con ? g_con[3 * g + 2] : 0.0;
      // conic = (c, -b, a) / det;  o' = o * sq(det0 / det)
      const double inv = 1.0 / f.det;
      double g_det = -(gca * f.c - gcb * f.b + gcc * f.a) * inv * inv;
      double ga = gcc * inv, gc = gca * inv, gb = -gcb * inv, g_det0 = 0.0;
      g_opac[g] = (T)(gop * f.sq);
      if (f.aa_active) {
        const double gr = gop * (double)opac[g] * 0.5 / f.sq;
        g_det0 = gr * inv;
        g_det -= gr * f.det0 * inv * inv;
      }
      const double a0 = f.a - DIL, c0 = f.c - DIL;
      ga += g_det * f.c + g_det0 * c0;
      gc += g_det * f.a + g_det0 * a0;
      gb += -2 * f.b * (g_det + g_det0);
      // (a, b, c) = (A0.A0, A0.A1, A1.A1);  A = M Rq diag(s)
      double gA[6];
      for (int j = 0; j < 3; ++j) {
        gA[j] = 2 * ga * f.A[j] + gb * f.A[3 + j];
        gA[3 + j] = gb * f.A[j] + 2 * gc * f.A[3 + j];
      }
      double gM[6] = {0}, gR[9] = {0}, gsd[3] = {0};
      for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 3; ++j) {
          const double gAs = gA[3 * i + j] * f.s[j];  // d/d(M Rq)_ij
          double mr = 0;
          for (int k = 0; k < 3; ++k) {
            gM[3 * i + k] += gAs * f.Rq[3 * k + j];
            gR[3 * k + j] += f.M[3 * i + k] * gAs;
            mr += f.M[3 * i + k] * f.Rq[3 * k + j];
          }
          gsd[j] += gA[3 * i + j] * mr;
        }
      for (int j = 0; j < 3; ++j) gs[j] = (T)(gsd[j] * f.sok[j]);
      // Rq(qn), qn = q / |q|
      const double w = f.qn[0], x = f.qn[1], y = f.qn[2], zq = f.qn[3];
      const double gn[4] = {
          2 * (-zq * gR[1] + y * gR[2] + zq * gR[3] - x * gR[5] - y * gR[6] + x * gR[7]),
          2 * (y * gR[1] + zq * gR[2] + y * gR[3] - 2 * x * gR[4] - w * gR[5] + zq * gR[6] +
               w * gR[7] - 2 * x * gR[8]),
          2 * (-2 * y * gR[0] + x * gR[1] + w * gR[2] + x * gR[3] + zq * gR[5] - w * gR[6] +
               zq * gR[7] - 2 * y * gR[8]),
          2 * (-2 * zq * gR[0] - w * gR[1] + x * gR[2] + w * gR[3] - 2 * zq * gR[4] + y * gR[5] +
               x * gR[6] + y * gR[7])};
      const bool clamped = f.qnorm <= 1e-12;
      const double dotn = clamped ? 0.0 : gn[0] * w + gn[1] * x + gn[2] * y + gn[3] * zq;
      for (int i = 0; i < 4; ++i) gq[i] = (T)((gn[i] - f.qn[i] * dotn) / f.qnorm);
      // M = J R;  J(z, txz, tyz)
      double gJ[6];
      for (int i = 0; i < 2; ++i)
        for (int k = 0; k < 3; ++k)
          gJ[3 * i + k] =
              gM[3 * i] * R[3 * k] + gM[3 * i + 1] * R[3 * k + 1] + gM[3 * i + 2] * R[3 * k + 2];
      double gx = 0, gy = 0, gz = g_dep ? (double)g_dep[g] : 0.0;
      gz += -gJ[0] * jfx / (z * z) + gJ[2] * jfx * f.txz / (z * z) - gJ[4] * jfy / (z * z) +
            gJ[5] * jfy * f.tyz / (z * z);
      const double gtx = -gJ[2] * jfx / z * f.clx, gty = -gJ[5] * jfy / z * f.cly;
      gx += gtx / z; gz -= gtx * f.x / (z * z);
      gy += gty / z; gz -= gty * f.y / (z * z);
      gx += gu * fx / z; gz -= gu * fx * f.x / (z * z);
      gy += gv * fy / z; gz -= gv * fy * f.y / (z * z);
      for (int j = 0; j < 3; ++j) gm[j] = (T)(R[j] * gx + R[3 + j] * gy + R[6 + j] * gz);
    }
  });
}

}  // namespace

extern "C" {

// No C++ exception may cross the C ABI (see rasterize.cpp): 0 = done, 1 = failed.
#define IDOL_PROJ_EXPORT(T, SUF)                                                                 \
  int idol_project_fwd_##SUF(int N, const T* m, const T* q, const T* s, const T* o,              \
                             const double* cam, int aa, T* m2d, T* con, T* op, T* dep,           \
                             int32_t* rects, int nt) {                                           \
    try {                                                                                        \
      project_fwd<T>(N, m, q, s, o, cam, aa, m2d, con, op, dep, rects, nt);                      \
    } catch (...) {                                                                              \
      return 1;                                                                                  \
    }                                                                                            \
    return 0;                                                                                    \
  }                                                                                              \
  int idol_project_bwd_##SUF(int N, const T* m, const T* q, const T* s, const T* o,              \
                             const double* cam, int aa, const int32_t* rects, const T* gm2d,     \
                             const T* gcon, const T* gop, const T* gdep, T* gm, T* gq, T* gs,    \
                             T* go, int nt) {                                                    \
    try {                                                                                        \
      project_bwd<T>(N, m, q, s, o, cam, aa, rects, gm2d, gcon, gop, gdep, gm, gq, gs, go, nt);  \
    } catch (...) {                                                                              \
      return 1;                                                                                  \
    }                                                                                            \
    return 0;                                                                                    \
  }

IDOL_PROJ_EXPORT(float, f32)
IDOL_PROJ_EXPORT(double, f64)

}  // extern "C"
