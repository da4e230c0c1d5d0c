/* The dynamic filter's kernel as the one-seed run (results/paper_seed0/) built it with
   OHPL_KERNEL_MARCH=legacy: kept unchanged so that build still reproduces that run's agents. The
   kernel of every other build is filter_kernel.c, which computes the same bits as this source's
   builds without -march=native.

   The dynamic filter on the CPU, forward and backward (driven by ohpl/fused_filter.py).

   y = x * sigmoid(out(relu(conv4(relu(conv3(relu(conv2(relu(conv1(x))))))))))
   with conv1..4 3x3, 3 -> 3 maps, dilations OHPL_DILATIONS (set by fused_filter.py from
   network.FILTER_DILATIONS), and out a 1x1 conv: the math of DynamicFilter in ohpl/network.py. With 3 channels the work is too thin for a GEMM; here one pass
   computes the 3 output maps of 4 rows x 16 pixels at once, in registers.

   Each image's activations live in a per-thread scratch that stays in cache, as zero-bordered
   planes (4 rows above and below; 16 columns on the left, so that runs start aligned; rows padded
   to a multiple of 16 with at least 4 spare), so the inner loops have no edge cases. Backward
   recomputes them. Images are split over threads; weight gradients are written per image and
   summed by the caller, so results do not depend on the number of threads. */
#include <string.h>

enum { C = 3, K = 3, PAD = 4, LEFT = 16, BLOCK = 16, ROWS = 4, LAYERS = 4, SLOTS = LAYERS + 1, MAX_THREADS = 64 };
enum { TAPS = C * K * K, CONV_WEIGHTS = C * TAPS, CONV_PARAMS = CONV_WEIGHTS + C, N_PARAMS = LAYERS * CONV_PARAMS + C * C + C };
#ifndef OHPL_DILATIONS
#error "build with -DOHPL_DILATIONS=d1,d2,d3,d4 (ohpl/fused_filter.py does)"
#endif
static const int DILATION[] = {OHPL_DILATIONS};
_Static_assert(sizeof DILATION / sizeof DILATION[0] == LAYERS, "OHPL_DILATIONS needs one dilation per layer");
enum { RELU, RELU_MASK, LINEAR };

typedef struct { int h, w, pw, plane; } Geometry;

static Geometry geometry(int h, int w) {
  const int rounded = (w + BLOCK - 1) / BLOCK * BLOCK;
  Geometry g = {h, w, (LEFT + rounded + PAD + BLOCK - 1) / BLOCK * BLOCK, 0};
  g.plane = (h + 2 * PAD) * g.pw;
  return g;
}

/* For the caller: the parameter count and the thread limit. */
int ohpl_filter_n_params(void) { return N_PARAMS; }
int ohpl_filter_max_threads(void) { return MAX_THREADS; }

/* The instruction sets the compiler was allowed to use (for the provenance). */
const char *ohpl_filter_target(void) {
  return ""
#if defined(__x86_64__)
         "x86-64"
#elif defined(__aarch64__)
         "aarch64"
#else
         "other"
#endif
#ifdef __SSE4_2__
         " sse4.2"
#endif
#ifdef __AVX__
         " avx"
#endif
#ifdef __AVX2__
         " avx2"
#endif
#ifdef __FMA__
         " fma"
#endif
#ifdef __AVX512F__
         " avx512f"
#endif
#ifdef __ARM_NEON
         " neon"
#endif
      ;
}

/* Pixel (i, j) of a padded plane. */
static float *at(float *plane, Geometry g, int i, int j) { return plane + (i + PAD) * g.pw + j + LEFT; }
static const float *const_at(const float *plane, Geometry g, int i, int j) { return plane + (i + PAD) * g.pw + j + LEFT; }

static void zero_border(float *plane, Geometry g) {
  memset(plane, 0, sizeof(float) * PAD * g.pw);
  for (int i = 0; i < g.h; i++) {
    memset(at(plane, g, i, -LEFT), 0, sizeof(float) * LEFT);
    memset(at(plane, g, i, g.w), 0, sizeof(float) * (g.pw - LEFT - g.w));
  }
  memset(plane + (g.h + PAD) * g.pw, 0, sizeof(float) * PAD * g.pw);
}

/* 16 floats: GCC/Clang vector extensions, lowered to AVX-512, AVX2, SSE or NEON. */
typedef float vec __attribute__((vector_size(BLOCK * sizeof(float))));
typedef int mask_vec __attribute__((vector_size(BLOCK * sizeof(int))));
typedef float unaligned_vec __attribute__((vector_size(BLOCK * sizeof(float)), aligned(4), may_alias));

static vec load(const float *p) { return *(const unaligned_vec *)p; }
static vec keep_where_positive(vec v, vec test) { return (vec)((mask_vec)v & (test > 0.0f)); }
static vec select(mask_vec m, vec a, vec b) { return (vec)(((mask_vec)a & m) | ((mask_vec)b & ~m)); }

/* 1 / (1 + e^-v): e^u as 2^k e^r with |r| <= ln(2)/2 and Cephes' polynomial (relative error ~1e-7). */
static vec sigmoid(vec v) {
  const vec lo = (vec){0} - 87.0f, hi = (vec){0} + 88.0f, shifter = (vec){0} + 12582912.0f;  /* 1.5 * 2^23 */
  vec u = -v;
  u = select(u < lo, lo, select(u > hi, hi, u));
  const vec k = (u * 1.44269504088896341f + shifter) - shifter;  /* round(u / ln 2) */
  const vec r = u - k * 0.693359375f - k * -2.12194440e-4f;
  vec p = 1.9875691500e-4f * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * r * r + r + 1.0f;
  const vec scale = (vec)((__builtin_convertvector(k, mask_vec) + 127) << 23);
  return 1.0f / (1.0f + p * scale);
}

static float sum(vec v) {
  float s = 0.0f;
  for (int t = 0; t < BLOCK; t++) s += v[t];
  return s;
}

/* Rows i0 .. i0+rows-1 of out[co](i, j) = b[co] + sum over ci, ky, kx of
   w[co][ci][ky][kx] * in[ci](i + (ky-1)d, j + (kx-1)d), then RELU: max(v, 0); RELU_MASK: v where
   mask[co] > 0, else 0 (ReLU's backward); LINEAR: v. Writes the image interior only. Called with a
   constant `rows`, so the compiler keeps the rows x 3 accumulators in registers. */
static inline __attribute__((always_inline)) void conv3x3_rows(
    const float *in, float *out, const float *w, const float *b, int d, int mode, const float *mask,
    Geometry g, int i0, const int rows) {
  for (int j0 = 0; j0 < g.w; j0 += BLOCK) {
    vec acc[ROWS][C];
    for (int r = 0; r < rows; r++)
      for (int co = 0; co < C; co++) acc[r][co] = (vec){0} + (b ? b[co] : 0.0f);
    for (int ci = 0; ci < C; ci++)
      for (int ky = 0; ky < K; ky++)
        for (int kx = 0; kx < K; kx++) {
          const int tap = (ci * K + ky) * K + kx;
          const float w0 = w[tap], w1 = w[TAPS + tap], w2 = w[2 * TAPS + tap];
          const float *src = const_at(in + ci * g.plane, g, i0 + (ky - 1) * d, j0 + (kx - 1) * d);
          for (int r = 0; r < rows; r++) {
            const vec v = load(src + r * g.pw);
            acc[r][0] += w0 * v;
            acc[r][1] += w1 * v;
            acc[r][2] += w2 * v;
          }
        }
    const int n = g.w - j0 < BLOCK ? g.w - j0 : BLOCK;
    for (int r = 0; r < rows; r++)
      for (int co = 0; co < C; co++) {
        vec v = acc[r][co];
        if (mode == RELU) v = keep_where_positive(v, v);
        if (mode == RELU_MASK) v = keep_where_positive(v, load(const_at(mask + co * g.plane, g, i0 + r, j0)));
        float *dst = at(out + co * g.plane, g, i0 + r, j0);
        if (n == BLOCK) *(unaligned_vec *)dst = v;
        else for (int t = 0; t < n; t++) dst[t] = v[t];
      }
  }
}

static void conv3x3(const float *in, float *out, const float *w, const float *b, int d, int mode,
                    const float *mask, Geometry g) {
  int i = 0;
  for (; i + ROWS <= g.h; i += ROWS) conv3x3_rows(in, out, w, b, d, mode, mask, g, i, ROWS);
  for (; i < g.h; i++) conv3x3_rows(in, out, w, b, d, mode, mask, g, i, 1);
}

/* Gradients of conv3x3's weights and bias: gw[co][ci][ky][kx] = sum over i, j of
   grad[co](i, j) * in[ci](i + (ky-1)d, j + (kx-1)d). grad is zero outside the image, so every
   16-pixel run can be summed whole. */
static void conv3x3_grad(const float *in, const float *grad, float *gw, float *gb, int d, Geometry g) {
  for (int ci = 0; ci < C; ci++)
    for (int ky = 0; ky < K; ky++) {
      vec acc[C][K] = {{{0}}};
      for (int i = 0; i < g.h; i++) {
        const float *src = const_at(in + ci * g.plane, g, i + (ky - 1) * d, -d), *g0 = const_at(grad, g, i, 0);
        for (int j0 = 0; j0 < g.w; j0 += BLOCK) {
          const vec grads[C] = {load(g0 + j0), load(g0 + g.plane + j0), load(g0 + 2 * g.plane + j0)};
          for (int kx = 0; kx < K; kx++) {
            const vec v = load(src + j0 + kx * d);
            for (int co = 0; co < C; co++) acc[co][kx] += grads[co] * v;
          }
        }
      }
      for (int co = 0; co < C; co++)
        for (int kx = 0; kx < K; kx++) gw[((co * C + ci) * K + ky) * K + kx] = sum(acc[co][kx]);
    }
  for (int co = 0; co < C; co++) {
    vec acc = {0};
    for (int i = 0; i < g.h; i++)
      for (int j0 = 0; j0 < g.w; j0 += BLOCK) acc += load(const_at(grad + co * g.plane, g, i, j0));
    gb[co] = sum(acc);
  }
}

/* w[ci][co][2-ky][2-kx] from w[co][ci][ky][kx]: the transposed conv as a conv3x3. */
static void flip(const float *w, float *flipped) {
  for (int co = 0; co < C; co++)
    for (int ci = 0; ci < C; ci++)
      for (int ky = 0; ky < K; ky++)
        for (int kx = 0; kx < K; kx++)
          flipped[((ci * C + co) * K + (K - 1 - ky)) * K + (K - 1 - kx)] = w[((co * C + ci) * K + ky) * K + kx];
}

typedef struct {
  const float *params, *x, *grad_y;  /* x, y, grad_y, grad_x: (n, h, w, 3), channels last */
  float *y, *grad_x, *grad_params, *scratch;  /* grad_x may be NULL */
  Geometry g;
} Batch;

/* Pixel (i, j) of image n in a channels-last tensor. */
static size_t pixel(Geometry g, int n, int i, int j) { return (((size_t)n * g.h + i) * g.w + j) * C; }

/* Image n: x into slot 0, the four convs' outputs into slots 1..4. */
static void convs(const Batch *b, float *slots, int n) {
  const Geometry g = b->g;
  for (int p = 0; p < SLOTS * C; p++) zero_border(slots + p * g.plane, g);
  for (int i = 0; i < g.h; i++) {
    const float *src = b->x + pixel(g, n, i, 0);
    for (int c = 0; c < C; c++) {
      float *dst = at(slots + c * g.plane, g, i, 0);
      for (int j = 0; j < g.w; j++) dst[j] = src[j * C + c];
    }
  }
  for (int l = 0; l < LAYERS; l++) {
    const float *w = b->params + l * CONV_PARAMS;
    conv3x3(slots + l * C * g.plane, slots + (l + 1) * C * g.plane, w, w + CONV_WEIGHTS, DILATION[l], RELU, NULL, g);
  }
}

/* The attention map of map co at pixels (i, j0 .. j0+15): sigmoid of the 1x1 conv of slot 4. */
static inline __attribute__((always_inline)) vec attention(const Batch *b, const float *slots, int co, int i, int j0) {
  const Geometry g = b->g;
  const float *w = b->params + LAYERS * CONV_PARAMS + co * C, bias = b->params[LAYERS * CONV_PARAMS + C * C + co];
  const float *h = const_at(slots + LAYERS * C * g.plane, g, i, j0);
  return sigmoid(bias + w[0] * load(h) + w[1] * load(h + g.plane) + w[2] * load(h + 2 * g.plane));
}

static void forward_images(Batch *b, int thread, int begin, int end) {
  const Geometry g = b->g;
  float *slots = b->scratch + (size_t)thread * SLOTS * C * g.plane;
  for (int n = begin; n < end; n++) {
    convs(b, slots, n);
    for (int i = 0; i < g.h; i++)
      for (int j0 = 0; j0 < g.w; j0 += BLOCK) {
        vec y[C];
        for (int c = 0; c < C; c++) y[c] = load(const_at(slots + c * g.plane, g, i, j0)) * attention(b, slots, c, i, j0);
        float *dst = b->y + pixel(g, n, i, j0);
        for (int t = 0; t < BLOCK && j0 + t < g.w; t++)
          for (int c = 0; c < C; c++) dst[t * C + c] = y[c][t];
      }
  }
}

/* Recomputes the forward pass per image (nothing is kept between forward and backward: cheaper
   than a round trip through memory), then goes back through it. */
static void backward_images(Batch *b, int thread, int begin, int end) {
  const Geometry g = b->g;
  const float *out_w = b->params + LAYERS * CONV_PARAMS;
  float flipped[LAYERS][CONV_WEIGHTS];
  for (int l = 0; l < LAYERS; l++) flip(b->params + l * CONV_PARAMS, flipped[l]);
  float *slots = b->scratch + (size_t)thread * (SLOTS + 3) * C * g.plane;
  float *gz = slots + SLOTS * C * g.plane, *grad = gz + C * g.plane, *other = grad + C * g.plane;
  memset(gz, 0, sizeof(float) * 3 * C * g.plane);  /* only interiors are written below */
  for (int n = begin; n < end; n++) {
    convs(b, slots, n);
    const float *h = slots + LAYERS * C * g.plane;
    float *gp = b->grad_params + (size_t)n * N_PARAMS, *gp_out = gp + LAYERS * CONV_PARAMS;
    /* Through the product and the sigmoid: gz = dL/dy * x * a * (1 - a); dL/dx starts as dL/dy * a. */
    for (int i = 0; i < g.h; i++)
      for (int j0 = 0; j0 < g.w; j0 += BLOCK) {
        const int m = g.w - j0 < BLOCK ? g.w - j0 : BLOCK;
        const float *gy = b->grad_y + pixel(g, n, i, j0);
        float *gx = b->grad_x ? b->grad_x + pixel(g, n, i, j0) : NULL;
        for (int c = 0; c < C; c++) {
          const vec a = attention(b, slots, c, i, j0), x = load(const_at(slots + c * g.plane, g, i, j0));
          vec grad_y = {0};
          for (int t = 0; t < m; t++) grad_y[t] = gy[t * C + c];
          const vec v = grad_y * x * a * (1.0f - a);
          float *dst = at(gz + c * g.plane, g, i, j0);
          for (int t = 0; t < m; t++) dst[t] = v[t];
          if (gx) for (int t = 0; t < m; t++) gx[t * C + c] = grad_y[t] * a[t];
        }
      }
    /* The 1x1 conv: weight and bias gradients, and the gradient at the last ReLU's output. */
    for (int co = 0; co < C; co++) {
      for (int ci = 0; ci < C; ci++) {
        vec acc = {0};
        for (int i = 0; i < g.h; i++)
          for (int j0 = 0; j0 < g.w; j0 += BLOCK)
            acc += load(const_at(gz + co * g.plane, g, i, j0)) * load(const_at(h + ci * g.plane, g, i, j0));
        gp_out[co * C + ci] = sum(acc);
      }
      vec acc = {0};
      for (int i = 0; i < g.h; i++)
        for (int j0 = 0; j0 < g.w; j0 += BLOCK) acc += load(const_at(gz + co * g.plane, g, i, j0));
      gp_out[C * C + co] = sum(acc);
    }
    for (int ci = 0; ci < C; ci++)
      for (int i = 0; i < g.h; i++) {
        const float *hi = const_at(h + ci * g.plane, g, i, 0), *g0 = const_at(gz, g, i, 0);
        float *dst = at(grad + ci * g.plane, g, i, 0);
        for (int j = 0; j < g.w; j++) {
          const float v = out_w[ci] * g0[j] + out_w[C + ci] * g0[j + g.plane] + out_w[2 * C + ci] * g0[j + 2 * g.plane];
          dst[j] = hi[j] > 0.0f ? v : 0.0f;
        }
      }
    /* The four convs, last first; `grad` holds the gradient at the conv's output, after ReLU's mask. */
    for (int l = LAYERS - 1; l >= 0; l--) {
      const float *in = slots + l * C * g.plane;
      float *gw = gp + l * CONV_PARAMS;
      conv3x3_grad(in, grad, gw, gw + CONV_WEIGHTS, DILATION[l], g);
      if (l > 0) {
        conv3x3(grad, other, flipped[l], NULL, DILATION[l], RELU_MASK, in, g);
        float *swap = grad;
        grad = other;
        other = swap;
      } else if (b->grad_x) {
        conv3x3(grad, other, flipped[l], NULL, DILATION[l], LINEAR, NULL, g);
        for (int i = 0; i < g.h; i++) {
          float *gx = b->grad_x + pixel(g, n, i, 0);
          for (int c = 0; c < C; c++) {
            const float *src = const_at(other + c * g.plane, g, i, 0);
            for (int j = 0; j < g.w; j++) gx[j * C + c] += src[j];
          }
        }
      }
    }
  }
}

/* Splits the images over threads, on the OpenMP runtime PyTorch itself uses (fused_filter.py links
   it), so the kernel runs on PyTorch's warm threads instead of competing with them. */
static void parallel(void (*run)(Batch *, int, int, int), Batch *batch, int n, int threads) {
  if (threads > n) threads = n;
  if (threads > MAX_THREADS) threads = MAX_THREADS;
  if (threads < 1) threads = 1;
#pragma omp parallel for schedule(static, 1) num_threads(threads)
  for (int t = 0; t < threads; t++) run(batch, t, n * t / threads, n * (t + 1) / threads);
}

/* Floats of scratch per thread that forward and backward need. */
long ohpl_filter_scratch(int h, int w, int backward) {
  return (long)(backward ? SLOTS + 3 : SLOTS) * C * geometry(h, w).plane;
}

/* y = x * attention(x); x, y: (n, h, w, 3) contiguous (threads: at most min(n, MAX_THREADS) are used). */
void ohpl_filter_forward(const float *params, const float *x, float *y, float *scratch, int n, int h, int w, int threads) {
  Batch b = {params, x, NULL, y, NULL, NULL, scratch, geometry(h, w)};
  parallel(forward_images, &b, n, threads);
}

/* grad_params: (n, N_PARAMS), one row per image; grad_x may be NULL. */
void ohpl_filter_backward(const float *params, const float *x, const float *grad_y, float *grad_x, float *grad_params,
                          float *scratch, int n, int h, int w, int threads) {
  Batch b = {params, x, grad_y, NULL, grad_x, grad_params, scratch, geometry(h, w)};
  parallel(backward_images, &b, n, threads);
}
