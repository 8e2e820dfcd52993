#include "skyreg/eval/order_statistics.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "skyreg/core/error.hpp"

namespace skyreg::eval {

size_t count_selected(const uint8_t* mask, size_t n);

namespace {
constexpr size_t kBuckets = 8192;
constexpr size_t kSmall = 4096;  // below this, nth_element directly
constexpr int kMaxDepth = 8;

// Ranks must be ascending: each nth_element then works on the part above the previous rank.
void select_small(std::vector<double>& c, const std::vector<size_t>& ranks, std::vector<double>& out) {
  size_t lo = 0;
  for (size_t r : ranks) {
    std::nth_element(c.begin() + std::ptrdiff_t(lo), c.begin() + std::ptrdiff_t(r), c.end());
    out.push_back(c[r]);
    lo = r;
  }
}

// Values of the ascending `ranks` among the selected v[i] (mask[i] != 0, or all when Masked is false),
// all within [lo, hi]. The input is only read, never reordered or copied: a full-size raster needs
// no second buffer, and only the few values of the wanted buckets are gathered.
template <bool Masked>
void select_bucketed(const double* v, const uint8_t* mask, size_t n, size_t count, double lo, double hi,
                     const std::vector<size_t>& ranks, std::vector<double>& out, int depth) {
  auto selected = [&](size_t i) { return !Masked || mask[i] != 0; };
  if (count <= kSmall || depth > kMaxDepth || count >= (size_t(1) << 32)) {  // 32-bit bucket counts
    std::vector<double> c;
    c.reserve(count);
    for (size_t i = 0; i < n; ++i)
      if (selected(i)) c.push_back(v[i]);
    select_small(c, ranks, out);
    return;
  }
  if (!(hi > lo)) {  // all values equal
    out.insert(out.end(), ranks.size(), lo);
    return;
  }
  const double scale = double(kBuckets) / (hi - lo), top = double(kBuckets - 1);
  // Clamped in floating point before the conversion, which is then always defined.
  auto bucket = [&](double x) {
    const double f = (x - lo) * scale;
    return int64_t(f >= 0 ? (f < top ? f : top) : 0.0);
  };
  std::array<uint32_t, kBuckets> hist{};
  for (size_t i = 0; i < n; ++i)
    if (selected(i)) ++hist[size_t(bucket(v[i]))];
  size_t cum = 0, b = 0, r = 0;
  std::vector<double> members;
  while (r < ranks.size()) {
    while (cum + hist[b] <= ranks[r]) cum += hist[b++];
    std::vector<size_t> local;
    while (r < ranks.size() && ranks[r] < cum + hist[b]) local.push_back(ranks[r++] - cum);
    members.clear();
    members.reserve(hist[b]);
    double mlo = INFINITY, mhi = -INFINITY;
    for (size_t i = 0; i < n; ++i)
      if (selected(i) && bucket(v[i]) == int64_t(b)) {
        members.push_back(v[i]);
        mlo = std::min(mlo, v[i]);
        mhi = std::max(mhi, v[i]);
      }
    // A crowded bucket (heavy tails squeeze most values into one) is bucketed again over its own range;
    // one that did not shrink at all goes to nth_element.
    if (members.size() <= kSmall || members.size() == count) select_small(members, local, out);
    else select_bucketed<false>(members.data(), nullptr, members.size(), members.size(), mlo, mhi, local, out, depth + 1);
  }
}

}  // namespace

size_t count_selected(const uint8_t* mask, size_t n) {
  if (!mask) return n;
  size_t c = 0;
  for (size_t i = 0; i < n; ++i) c += mask[i] != 0;
  return c;
}

std::vector<double> order_statistics(const double* v, const uint8_t* mask, size_t n, const std::vector<size_t>& ks,
                                     const double* range, size_t count) {
  if (!count) count = count_selected(mask, n);
  std::vector<size_t> order(ks.size());
  for (size_t j = 0; j < ks.size(); ++j) {
    if (ks[j] >= count) fail("order statistic rank out of range");
    order[j] = j;
  }
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return ks[a] < ks[b]; });
  std::vector<size_t> ranks;
  for (size_t j : order) ranks.push_back(ks[j]);
  std::vector<double> sorted_out;
  double lo = INFINITY, hi = -INFINITY;
  if (range) {
    lo = range[0];
    hi = range[1];
  } else {
    for (size_t i = 0; i < n; ++i)
      if (!mask || mask[i]) {
        lo = std::min(lo, v[i]);
        hi = std::max(hi, v[i]);
      }
  }
  if (mask) select_bucketed<true>(v, mask, n, count, lo, hi, ranks, sorted_out, 0);
  else select_bucketed<false>(v, nullptr, n, count, lo, hi, ranks, sorted_out, 0);
  std::vector<double> out(ks.size());
  for (size_t j = 0; j < order.size(); ++j) out[order[j]] = sorted_out[j];
  return out;
}

}  // namespace skyreg::eval
