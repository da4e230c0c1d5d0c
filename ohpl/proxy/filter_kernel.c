/* The dynamic filter on the CPU, forward and backward (driven by ohpl/fused_filter.py).

   y = x * sigmoid(out(relu(conv4(relu(conv3(relu(conv2(relu(conv1(x))))))))))
   with conv1..4 3x3, 3 -> 3 maps, dilations OHPL_DILATIONS (set by fused_filter.py from
   network.FILTER_DILATIONS), and out a 1x1 conv: the math of DynamicFilter in ohpl/network.py.
   With 3 channels the work is too thin for a GEMM; here one pass computes the 3 output maps of a
   tile of TILE_ROWS rows x TILE_VECS vectors at once, in registers.

   Vectors are the instruction set's own width (VW floats: 16 with AVX-512, 8 with AVX, 4
   otherwise) and the tile is sized to its register file, so no level spills. Every level with
   FMA computes the same bits, and every level without it: each pixel's sum runs over the taps in
   one fixed order, and every reduction over pixels keeps BLOCK (16) partial sums, pixel j in
   partial j % 16, added in order at the end, whatever VW is (with -ffp-contract=fast, as
   fused_filter.py builds it: a product and its add are one FMA wherever the level has FMA).

   Each image's activations live in zero-bordered planes (4 rows above and below; 16 columns on
   the left, so that runs start aligned; rows padded to a multiple of 16 with at least 4 spare), so
   the inner loops have no edge cases: in a per-thread scratch that stays in cache, which the
   backward recomputes them in, or in the memory the forward saves them in, which the backward
   reads in place. Images are split over threads; weight gradients are written per image and
   summed by the caller, so results do not depend on the number of threads. */
#include <string.h>

#ifdef VW /* given on the command line (the tests build the AVX-512 shape on any CPU) */
#elif defined(__AVX512F__)
#define VW 16
#elif defined(__AVX__)
#define VW 8
#else
#define VW 4
#endif
/* Tile of a conv pass: 3 * TILE_ROWS * TILE_VECS accumulators, beside 3 weights, a load and (without
   FMA) a product: 17 of 32 registers with AVX-512, 14 of 16 otherwise (4 rows with AVX2 and FMA
   were no faster). */
#ifndef TILE_ROWS
#if VW == 16
#define TILE_ROWS 4
#else
#define TILE_ROWS 3
#endif
#endif
#ifndef TILE_VECS
#define TILE_VECS 1
#endif

enum { C = 3, K = 3, PAD = 4, LEFT = 16, BLOCK = 16, LAYERS = 4, SLOTS = LAYERS + 1, MAX_THREADS = 64 };
enum { TAPS = C * K * K, CONV_WEIGHTS = C * TAPS, CONV_PARAMS = CONV_WEIGHTS + C, N_PARAMS = LAYERS * CONV_PARAMS + C * C + C };
_Static_assert(BLOCK % VW == 0, "a block is a whole number of vectors");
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

#define STR_(x) #x
#define STR(x) STR_(x)
/* The instruction sets the compiler was allowed to use and the tile (for the provenance). */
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
         "; vectors of " STR(VW) " floats, tiles of " STR(TILE_ROWS) " rows x " STR(TILE_VECS) " vectors";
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

/* VW floats: GCC/Clang vector extensions at the instruction set's width. */
typedef float vec __attribute__((vector_size(VW * sizeof(float))));
typedef int mask_vec __attribute__((vector_size(VW * sizeof(int))));
typedef float unaligned_vec __attribute__((vector_size(VW * sizeof(float)), aligned(4), may_alias));

static vec load(const float *p) { return *(const unaligned_vec *)p; }
static void store(float *p, vec v) { *(unaligned_vec *)p = v; }
static vec splat(float s) {
  vec v;
  for (int t = 0; t < VW; t++) v[t] = s;
  return v;
}
static vec keep_where_positive(vec v, vec test) { return (vec)((mask_vec)v & (test > 0.0f)); }
static vec select(mask_vec m, vec a, vec b) { return (vec)(((mask_vec)a & m) | ((mask_vec)b & ~m)); }

/* 1 / (1 + e^-v): e^u as 2^k e^r with |r| <= ln(2)/2 and Cephes' polynomial (relative error ~1e-7). */
static inline __attribute__((always_inline)) vec sigmoid(vec v) {
  const vec lo = splat(-87.0f), hi = splat(88.0f), shifter = splat(12582912.0f);  /* 1.5 * 2^23 */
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

/* BLOCK partial sums, added in order. */
static float sum(const float partial[BLOCK]) {
  float s = 0.0f;
  for (int t = 0; t < BLOCK; t++) s += partial[t];
  return s;
}

/* Sum over the image of a[co](i, j) * b(i, j), b = NULL for 1: BLOCK partial sums per
   co (pixel j in partial j % BLOCK), summed in order. */
static void plane_sums(const float *a, const float *b, float out[C], Geometry g) {
  for (int co = 0; co < C; co++) {
    float partial[BLOCK];
    for (int h = 0; h < BLOCK; h += VW) {
      vec acc = {0};
      for (int i = 0; i < g.h; i++) {
        const float *ai = const_at(a + co * g.plane, g, i, h), *bi = b ? const_at(b, g, i, h) : NULL;
        for (int j0 = 0; j0 < g.w; j0 += BLOCK) acc += bi ? load(ai + j0) * load(bi + j0) : load(ai + j0);
      }
      store(partial + h, acc);
    }
    out[co] = sum(partial);
  }
}

/* Rows i0 .. i0+rows-1, columns j0 .. j0 + vecs * VW - 1 of out[co](i, j) = b[co] + sum over
   ci, ky, kx of w[co][ci][ky][kx] * in[ci](i + (ky-1)d, j + (kx-1)d), then RELU: max(v, 0);
   RELU_MASK: v where mask[co] > 0, else 0 (ReLU's backward); LINEAR: v. Writes the image interior
   only. Called with constant `rows` and `vecs`, so the accumulators stay in registers. */
static inline __attribute__((always_inline)) void conv3x3_tile(
    const float *in, float *out, const float *w, const float *b, const int *off, int mode, const float *mask,
    Geometry g, int i0, int j0, const int rows, const int vecs) {
  vec acc[TILE_ROWS][TILE_VECS][C];
  for (int r = 0; r < rows; r++)
    for (int v = 0; v < vecs; v++)
      for (int co = 0; co < C; co++) acc[r][v][co] = (vec){0} + (b ? b[co] : 0.0f);
  const float *base = const_at(in, g, i0, j0);
#pragma GCC unroll 3
  for (int tap = 0; tap < TAPS; tap++) {  /* unrolled whole, the code outgrows the CPU's decoded-op cache */
    const float w0 = w[tap], w1 = w[TAPS + tap], w2 = w[2 * TAPS + tap], *src = base + off[tap];
    for (int r = 0; r < rows; r++)
      for (int v = 0; v < vecs; v++) {
        const vec x = load(src + r * g.pw + v * VW);
        acc[r][v][0] += w0 * x;
        acc[r][v][1] += w1 * x;
        acc[r][v][2] += w2 * x;
      }
  }
  for (int r = 0; r < rows; r++)
    for (int v = 0; v < vecs; v++) {
      const int j = j0 + v * VW, n = g.w - j < VW ? g.w - j : VW;
      for (int co = 0; co < C; co++) {
        vec y = acc[r][v][co];
        if (mode == RELU) y = keep_where_positive(y, y);
        if (mode == RELU_MASK) y = keep_where_positive(y, load(const_at(mask + co * g.plane, g, i0 + r, j)));
        float *dst = at(out + co * g.plane, g, i0 + r, j);
        if (n == VW) store(dst, y);
        else for (int t = 0; t < n; t++) dst[t] = y[t];
      }
    }
}

static inline __attribute__((always_inline)) void conv3x3_rows(
    const float *in, float *out, const float *w, const float *b, int d, int mode, const float *mask,
    Geometry g, int i0, const int rows) {
  int off[TAPS];  /* where each tap reads, from the output pixel */
  for (int ci = 0; ci < C; ci++)
    for (int ky = 0; ky < K; ky++)
      for (int kx = 0; kx < K; kx++) off[(ci * K + ky) * K + kx] = ci * g.plane + (ky - 1) * d * g.pw + (kx - 1) * d;
  const int width = (g.w + VW - 1) / VW * VW;
  int j0 = 0;
  for (; j0 + TILE_VECS * VW <= width; j0 += TILE_VECS * VW) conv3x3_tile(in, out, w, b, off, mode, mask, g, i0, j0, rows, TILE_VECS);
  for (; j0 < g.w; j0 += VW) conv3x3_tile(in, out, w, b, off, mode, mask, g, i0, j0, rows, 1);
}

static void conv3x3(const float *in, float *out, const float *w, const float *b, int d, int mode,
                    const float *mask, Geometry g) {
  int i = 0;
  for (; i + TILE_ROWS <= g.h; i += TILE_ROWS) conv3x3_rows(in, out, w, b, d, mode, mask, g, i, TILE_ROWS);
  for (; i < g.h; i++) conv3x3_rows(in, out, w, b, d, mode, mask, g, i, 1);
}

/* Gradients of conv3x3's weights and bias: gw[co][ci][ky][kx] = sum over i, j of
   grad[co](i, j) * in[ci](i + (ky-1)d, j + (kx-1)d). grad is zero outside the image, so every
   16-pixel run can be summed whole. */
static void conv3x3_grad(const float *in, const float *grad, float *gw, float *gb, int d, Geometry g) {
  enum { STRIP = 4 };  /* rows a pass: the grad and input rows it reads stay in the L1 cache */
  float partial[C][K][C][K][BLOCK] = {{{{{0}}}}};  /* [ci][ky][co][kx]: pixel j's sums in partial j % 16 */
  const int blocks = (g.w + BLOCK - 1) / BLOCK;
  for (int i0 = 0; i0 < g.h; i0 += STRIP) {
    const int rows = g.h - i0 < STRIP ? g.h - i0 : STRIP;
    for (int ci = 0; ci < C; ci++)
      for (int ky = 0; ky < K; ky++)
        for (int h = 0; h < BLOCK; h += VW) {
          float (*sums)[K][BLOCK] = partial[ci][ky];
          vec acc[C][K];
          for (int co = 0; co < C; co++)
            for (int kx = 0; kx < K; kx++) acc[co][kx] = load(sums[co][kx] + h);
          const float *src = const_at(in + ci * g.plane, g, i0 + (ky - 1) * d, h - d), *g0 = const_at(grad, g, i0, h);
          for (int k = 0, j0 = 0; k < rows * blocks; k++, j0 += BLOCK) {  /* rows i, runs j0: one loop */
            if (j0 == blocks * BLOCK) j0 = 0, src += g.pw, g0 += g.pw;
            const vec grads[C] = {load(g0 + j0), load(g0 + g.plane + j0), load(g0 + 2 * g.plane + j0)};
            for (int kx = 0; kx < K; kx++) {
              const vec v = load(src + j0 + kx * d);
              for (int co = 0; co < C; co++) acc[co][kx] += grads[co] * v;
            }
          }
          for (int co = 0; co < C; co++)
            for (int kx = 0; kx < K; kx++) store(sums[co][kx] + h, acc[co][kx]);
        }
  }
  for (int ci = 0; ci < C; ci++)
    for (int ky = 0; ky < K; ky++)
      for (int co = 0; co < C; co++)
        for (int kx = 0; kx < K; kx++) gw[((co * C + ci) * K + ky) * K + kx] = sum(partial[ci][ky][co][kx]);
  plane_sums(grad, NULL, gb, g);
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
  const float *params, *x, *grad_y;  /* x, y, grad_x: (n, h, w, 3), channels last; grad_y: any strides */
  float *y, *grad_x, *grad_params, *scratch, *saved;  /* grad_x, saved may be NULL */
  Geometry g;
  long gy_stride[4];  /* grad_y's strides, in floats: (n, c, h, w), or (n, c', bh, bw) of its f x f blocks */
  int f, bh, bw;      /* grad_y(n, c, i, j) = block (n, (c * f + i % f) * f + j % f, i / f, j / f), 0 past f * (bh, bw) */
} Batch;

/* Pixel (i, j) of image n in a channels-last tensor. */
static size_t pixel(Geometry g, int n, int i, int j) { return (((size_t)n * g.h + i) * g.w + j) * C; }

/* What a forward saves for its backward, image n: its slots (x, the four convs' outputs) and the
   attention map, as the planes they were computed in (no copy either way). */
enum { SAVED = (SLOTS + 1) * C };  /* planes per image */
static float *saved_image(const Batch *b, int n) { return b->saved + (size_t)n * SAVED * b->g.plane; }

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

/* The attention map of map co at pixels (i, j0 .. j0+VW-1): sigmoid of the 1x1 conv of slot 4. */
static inline __attribute__((always_inline)) vec attention(const Batch *b, const float *slots, int co, int i, int j0) {
  const Geometry g = b->g;
  const float *w = b->params + LAYERS * CONV_PARAMS + co * C, bias = b->params[LAYERS * CONV_PARAMS + C * C + co];
  const float *h = const_at(slots + LAYERS * C * g.plane, g, i, j0);
  return sigmoid(bias + w[0] * load(h) + w[1] * load(h + g.plane) + w[2] * load(h + 2 * g.plane));
}

static void forward_images(Batch *b, int thread, int begin, int end) {
  const Geometry g = b->g;
  float *scratch = b->scratch + (size_t)thread * (SLOTS + 1) * C * g.plane;
  for (int n = begin; n < end; n++) {
    float *slots = b->saved ? saved_image(b, n) : scratch, *att = slots + SLOTS * C * g.plane;
    convs(b, slots, n);
    for (int i = 0; i < g.h; i++)
      for (int j0 = 0; j0 < g.w; j0 += VW) {
        float y[C][VW];  /* interleaved into channels-last from memory: lane extracts are slower */
        for (int c = 0; c < C; c++) {
          const vec a = attention(b, slots, c, i, j0);
          if (b->saved) store(at(att + c * g.plane, g, i, j0), a);  /* past the image: the row's spare floats */
          store(y[c], load(const_at(slots + c * g.plane, g, i, j0)) * a);
        }
        float *dst = b->y + pixel(g, n, i, j0);
        for (int t = 0; t < VW && j0 + t < g.w; t++)
          for (int c = 0; c < C; c++) dst[t * C + c] = y[c][t];
      }
  }
}

/* Through the product and the sigmoid, image n: gz = dL/dy * x * a * (1 - a); dL/dx starts as
   dL/dy * a. `gy` receives dL/dy as planes (zero outside the image). */
static void backward_pointwise(const Batch *b, const float *slots, float *gy, float *gz, int n) {
  const float *att = b->saved ? slots + SLOTS * C * b->g.plane : NULL;  /* as the forward saved it */
  const Geometry g = b->g;
  const long *s = b->gy_stride;
  const int f = b->f;
  const int covered_w = b->bw * f < g.w ? b->bw * f : g.w;
  for (int c = 0; c < C; c++)
    for (int i = 0; i < g.h; i++) {
      const float *src = b->grad_y + n * s[0] + ((c * f + i % f) * f) * s[1] + i / f * s[2];
      float *dst = at(gy + c * g.plane, g, i, 0);
      if (i >= b->bh * f) memset(dst, 0, sizeof(float) * g.w);  /* past the blocks: 0 */
      else if (f == 1 && s[3] == 1) memcpy(dst, src, sizeof(float) * g.w);
      else {
        for (int sx = 0; sx < f; sx++)
          for (int bx = 0, j = sx; j < covered_w; bx++, j += f) dst[j] = src[sx * s[1] + bx * s[3]];
        memset(dst + covered_w, 0, sizeof(float) * (g.w - covered_w));
      }
    }
  for (int i = 0; i < g.h; i++)
    for (int j0 = 0; j0 < g.w; j0 += VW) {
      const int m = g.w - j0 < VW ? g.w - j0 : VW;
      vec ga[C];
      for (int c = 0; c < C; c++) {
        const vec a = att ? load(const_at(att + c * g.plane, g, i, j0)) : attention(b, slots, c, i, j0);
        const vec x = load(const_at(slots + c * g.plane, g, i, j0));
        const vec grad_y = load(const_at(gy + c * g.plane, g, i, j0));
        const vec v = grad_y * x * a * (1.0f - a);
        float *dst = at(gz + c * g.plane, g, i, j0);
        if (m == VW) store(dst, v);
        else for (int t = 0; t < m; t++) dst[t] = v[t];
        ga[c] = grad_y * a;
      }
      if (b->grad_x) {
        float *gx = b->grad_x + pixel(g, n, i, j0);
        for (int t = 0; t < m; t++)
          for (int c = 0; c < C; c++) gx[t * C + c] = ga[c][t];
      }
    }
}

/* Goes back through the forward pass of each image: its planes where the forward saved them, or
   recomputed when saved is NULL. */
static void backward_images(Batch *b, int thread, int begin, int end) {
  const Geometry g = b->g;
  const float *out_w = b->params + LAYERS * CONV_PARAMS;
  float flipped[LAYERS][CONV_WEIGHTS];
  for (int l = 0; l < LAYERS; l++) flip(b->params + l * CONV_PARAMS, flipped[l]);
  float *scratch = b->scratch + (size_t)thread * (SLOTS + 4) * C * g.plane;  /* slots, attention, gz, grad, other */
  float *gz = scratch + (SLOTS + 1) * C * g.plane, *grad = gz + C * g.plane, *other = grad + C * g.plane, *gy = other;
  memset(gz, 0, sizeof(float) * 3 * C * g.plane);  /* only interiors are written below */
  for (int n = begin; n < end; n++) {
    float *slots = b->saved ? saved_image(b, n) : scratch;
    if (!b->saved) convs(b, slots, n);
    const float *h = slots + LAYERS * C * g.plane;
    float *gp = b->grad_params + (size_t)n * N_PARAMS, *gp_out = gp + LAYERS * CONV_PARAMS;
    backward_pointwise(b, slots, gy, gz, n);  /* gy: `other`, free until the convs */
    /* The 1x1 conv: weight and bias gradients, and the gradient at the last ReLU's output. */
    for (int co = 0; co < C; co++) {
      float sums[C];
      plane_sums(h, gz + co * g.plane, sums, g);
      for (int ci = 0; ci < C; ci++) gp_out[co * C + ci] = sums[ci];
    }
    plane_sums(gz, NULL, gp_out + C * C, g);
    for (int ci = 0; ci < C; ci++)
      for (int i = 0; i < g.h; i++) {
        const float *hi = const_at(h + ci * g.plane, g, i, 0), *g0 = const_at(gz, g, i, 0);
        float *dst = at(grad + ci * g.plane, g, i, 0);
        for (int j = 0; j < g.w; j += VW) {  /* columns past the image: hi is 0 there, so 0 is written */
          const vec v = out_w[ci] * load(g0 + j) + out_w[C + ci] * load(g0 + j + g.plane) + out_w[2 * C + ci] * load(g0 + j + 2 * g.plane);
          store(dst + j, keep_where_positive(v, load(hi + j)));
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

/* Floats per image that a forward saves for the backward; 0 where recomputing them is faster (with
   AVX-512, measured: 22.8 against 27.6 ms per update; with AVX2 saving is faster). */
long ohpl_filter_saved(int h, int w) { return VW == 16 ? 0 : (long)SAVED * geometry(h, w).plane; }

/* Floats of scratch per thread that forward and backward need. */
long ohpl_filter_scratch(int h, int w, int backward) {
  return (long)(backward ? SLOTS + 4 : SLOTS + 1) * C * geometry(h, w).plane;
}

/* y = x * attention(x); x, y: (n, h, w, 3) contiguous (threads: at most min(n, MAX_THREADS) are used).
   saved: NULL, or n * ohpl_filter_saved(h, w) floats that receive each image's activations for the backward. */
void ohpl_filter_forward(const float *params, const float *x, float *y, float *scratch, float *saved, int n, int h, int w, int threads) {
  Batch b = {params, x, NULL, y, NULL, NULL, scratch, saved, geometry(h, w), {0}, 1, h, w};
  parallel(forward_images, &b, n, threads);
}

/* grad_params: (n, N_PARAMS), one row per image; grad_x may be NULL; saved: what the forward saved,
   or NULL to recompute it. grad_y: (n, 3, h, w) with strides grad_y_strides (4 longs), f = 1; or
   f > 1: the (n, 3 f f, bh, bw) blocks whose pixel_shuffle by f, zero-padded to (h, w), it is (the
   input gradient of a conv of stride f, as a transposed conv gives it: no copy). */
void ohpl_filter_backward(const float *params, const float *x, const float *grad_y, const long *grad_y_strides,
                          int f, int bh, int bw, float *grad_x, float *grad_params, float *scratch, float *saved,
                          int n, int h, int w, int threads) {
  Batch b = {params, x, grad_y, NULL, grad_x, grad_params, scratch, saved, geometry(h, w),
             {grad_y_strides[0], grad_y_strides[1], grad_y_strides[2], grad_y_strides[3]}, f, bh, bw};
  parallel(backward_images, &b, n, threads);
}

