// Bucket selection must return exactly the sorted array's values, whatever the distribution.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "skyreg/core/error.hpp"
#include "skyreg/eval/order_statistics.hpp"

using skyreg::eval::order_statistics;

namespace {
void check(const std::vector<double>& v, const std::vector<uint8_t>* mask, const char* what) {
  std::vector<double> sel;
  for (size_t i = 0; i < v.size(); ++i)
    if (!mask || (*mask)[i]) sel.push_back(v[i]);
  std::vector<double> sorted = sel;
  std::sort(sorted.begin(), sorted.end());
  const size_t m = sorted.size();
  std::vector<size_t> ks{m / 2, 0, m - 1, m / 2 - 1, size_t(0.95 * double(m - 1)), m / 2, 7};
  for (auto& k : ks) k = std::min(k, m - 1);
  const auto got = order_statistics(v.data(), mask ? mask->data() : nullptr, v.size(), ks);
  for (size_t j = 0; j < ks.size(); ++j) EXPECT_EQ(got[j], sorted[ks[j]]) << what << " rank " << ks[j];
}
}  // namespace

TEST(OrderStatistics, EqualsSortingOnHardDistributions) {
  std::mt19937_64 rng(5);
  const size_t n = 300000;
  std::vector<double> uniform(n), skewed(n), dup(n), outliers(n), constant(n, 3.25);
  std::uniform_real_distribution<double> u(0, 1);
  std::lognormal_distribution<double> ln(0, 2.5);
  for (size_t i = 0; i < n; ++i) {
    uniform[i] = u(rng);
    skewed[i] = ln(rng);                  // heavy tail: most values in the first buckets
    dup[i] = double(int(u(rng) * 5));     // five distinct values
    outliers[i] = (i % 1000 == 0) ? 1e9 : 10 + u(rng);  // far outliers squeeze the rest into one bucket
  }
  check(uniform, nullptr, "uniform");
  check(skewed, nullptr, "lognormal");
  check(dup, nullptr, "duplicates");
  check(outliers, nullptr, "outliers");
  check(constant, nullptr, "constant");
  std::vector<uint8_t> mask(n);
  for (size_t i = 0; i < n; ++i) mask[i] = u(rng) > 0.3;
  check(skewed, &mask, "masked");
  std::vector<double> tiny{2, 1};
  check(tiny, nullptr, "two values");
  EXPECT_THROW(order_statistics(tiny.data(), nullptr, 2, {2}), skyreg::Error);
}
