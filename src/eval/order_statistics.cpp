#include "skyreg/eval/order_statistics.hpp"

#include <algorithm>
#include <cmath>

#include "skyreg/core/error.hpp"

namespace skyreg::eval {

namespace {
constexpr size_t kBuckets = 8192;
constexpr size_t kSmall = 4096;  // below this, nth_element directly

// Selects ranks (sorted ascending, each < n) from candidates that pass `take(i)`; `value(i)` reads them.
template <class Take, class Value>
void select_into(size_t n, size_t count, Take take, Value value, const std::vector<size_t>& ranks,
                 std::vector<double>& out, int depth);

void select_dense(std::vector<double>& c, const std::vector<size_t>& ranks, std::vector<double>& out, int depth);

void select_small(std::vector<double>& c, const std::vector<size_t>& ranks, std::vector<double>& out) {
  // Ascending ranks: each nth_element works on the part above the previous rank.
  size_t lo = 0;
  for (size_t r : ranks) {
    std::nth_element(c.begin() + std::ptrdiff_t(lo), c.begin() + std::ptrdiff_t(r), c.end());
    out.push_back(c[r]);
    lo = r;
  }
}

template <class Take, class Value>
void select_into(size_t n, size_t count, Take take, Value value, const std::vector<size_t>& ranks,
                 std::vector<double>& out, int depth) {
  if (count <= kSmall || depth > 6) {
    std::vector<double> c;
    c.reserve(count);
    for (size_t i = 0; i < n; ++i)
      if (take(i)) c.push_back(value(i));
    select_small(c, ranks, out);
    return;
  }
  double lo = INFINITY, hi = -INFINITY;
  for (size_t i = 0; i < n; ++i)
    if (take(i)) { const double x = value(i); lo = std::min(lo, x); hi = std::max(hi, x); }
  if (!(hi > lo)) {  // all equal
    for (size_t k = 0; k < ranks.size(); ++k) out.push_back(lo);
    return;
  }
  const double scale = double(kBuckets) / (hi - lo);
  auto bucket = [&](double x) { return std::min(kBuckets - 1, size_t((x - lo) * scale)); };
  std::vector<size_t> hist(kBuckets, 0);
  for (size_t i = 0; i < n; ++i)
    if (take(i)) ++hist[bucket(value(i))];
  // Group the ranks by the bucket that holds them.
  size_t cum = 0, b = 0, r = 0;
  while (r < ranks.size()) {
    while (cum + hist[b] <= ranks[r]) cum += hist[b++];
    std::vector<size_t> local;
    while (r < ranks.size() && ranks[r] < cum + hist[b]) local.push_back(ranks[r++] - cum);
    std::vector<double> members;
    members.reserve(hist[b]);
    for (size_t i = 0; i < n; ++i)
      if (take(i)) { const double x = value(i); if (bucket(x) == b) members.push_back(x); }
    if (members.size() <= kSmall || members.size() * 2 > count) select_small(members, local, out);
    else select_dense(members, local, out, depth + 1);  // a crowded bucket: bucket it again
  }
}

void select_dense(std::vector<double>& c, const std::vector<size_t>& ranks, std::vector<double>& out, int depth) {
  select_into(c.size(), c.size(), [](size_t) { return true; }, [&c](size_t i) { return c[i]; }, ranks, out, depth);
}
}  // namespace

size_t count_selected(const uint8_t* mask, size_t n) {
  if (!mask) return n;
  size_t c = 0;
  for (size_t i = 0; i < n; ++i) c += mask[i] != 0;
  return c;
}

std::vector<double> order_statistics(const double* v, const uint8_t* mask, size_t n, const std::vector<size_t>& ks) {
  const size_t count = count_selected(mask, n);
  std::vector<size_t> order(ks.size());
  for (size_t j = 0; j < ks.size(); ++j) {
    if (ks[j] >= count) fail("order statistic rank out of range");
    order[j] = j;
  }
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return ks[a] < ks[b]; });
  std::vector<size_t> ranks;
  for (size_t j : order) ranks.push_back(ks[j]);
  std::vector<double> sorted_out;
  if (mask) {
    // Masked input is a coordinate raster (lat or lon), nearly sorted along rows or columns:
    // introselect's median-of-3 pivots are near perfect there and beat bucketing (measured 3 ms
    // against 10 ms on 1080x1920), so gather and select directly.
    std::vector<double> c;
    c.reserve(count);
    for (size_t i = 0; i < n; ++i)
      if (mask[i]) c.push_back(v[i]);
    select_small(c, ranks, sorted_out);
  } else {
    select_into(n, count, [](size_t) { return true; }, [&](size_t i) { return v[i]; }, ranks, sorted_out, 0);
  }
  std::vector<double> out(ks.size());
  for (size_t j = 0; j < order.size(); ++j) out[order[j]] = sorted_out[j];
  return out;
}

}  // namespace skyreg::eval
