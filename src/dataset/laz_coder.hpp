#pragma once
// The entropy coder of LAZ, as LASzip (Apache-2.0) adapts Amir Said's FastAC: adaptive bit and symbol
// models, an arithmetic decoder over one stream's bytes, and integers coded as correctors to a
// prediction. Private to src/dataset/laz.cpp; every rule must match LASzip's encoder bit for bit.
#include <algorithm>
#include <cstdint>
#include <vector>

namespace skyreg::dataset::laz {

inline int32_t wrap_i32(int64_t v) { return int32_t(uint32_t(uint64_t(v))); }  // two's complement, no UB

// --- bytes of one stream (a chunk, or one layer of a chunk) ---
struct Bytes {
  const uint8_t* p = nullptr;
  const uint8_t* end = nullptr;
  bool overrun = false;  // read past the end: the stream is damaged (LASzip's encoder never needs it)
  uint8_t get() {
    if (p < end) return *p++;
    overrun = true;
    return 0;
  }
};

inline constexpr uint32_t kMinLength = 0x01000000u, kMaxLength = 0xFFFFFFFFu;
inline constexpr uint32_t kBitLengthShift = 13, kBitMaxCount = 1u << kBitLengthShift;
inline constexpr uint32_t kSymLengthShift = 15, kSymMaxCount = 1u << kSymLengthShift;

struct BitModel {
  uint32_t bit_0_count, bit_count, bit_0_prob, update_cycle, bits_until_update;
  BitModel() { init(); }
  void init() {
    bit_0_count = 1;
    bit_count = 2;
    bit_0_prob = 1u << (kBitLengthShift - 1);
    update_cycle = bits_until_update = 4;
  }
  void update() {
    if ((bit_count += update_cycle) > kBitMaxCount) {
      bit_count = (bit_count + 1) >> 1;
      bit_0_count = (bit_0_count + 1) >> 1;
      if (bit_0_count == bit_count) ++bit_count;
    }
    const uint32_t scale = 0x80000000u / bit_count;
    bit_0_prob = (bit_0_count * scale) >> (31 - kBitLengthShift);
    update_cycle = std::min<uint32_t>((5 * update_cycle) >> 2, 64);
    bits_until_update = update_cycle;
  }
};

// An adaptive model of `symbols` symbols. Models of over 16 symbols keep LASzip's decoder table,
// which narrows the search for a symbol to a few entries (the same symbol as a full bisection).
struct SymbolModel {
  uint32_t symbols = 0, total_count = 0, update_cycle = 0, symbols_until_update = 0;
  uint32_t table_size = 0, table_shift = 0;
  std::vector<uint32_t> distribution, symbol_count, table;
  explicit SymbolModel(uint32_t n = 2) : symbols(n), distribution(n), symbol_count(n) {
    if (n > 16) {
      uint32_t bits = 3;
      while (n > (1u << (bits + 2))) ++bits;
      table_size = 1u << bits;
      table_shift = kSymLengthShift - bits;
      table.resize(table_size + 2);
    }
    init();
  }
  void init() {
    total_count = 0;
    update_cycle = symbols;
    std::fill(symbol_count.begin(), symbol_count.end(), 1u);
    update();
    symbols_until_update = update_cycle = (symbols + 6) >> 1;
  }
  void update() {
    if ((total_count += update_cycle) > kSymMaxCount) {
      total_count = 0;
      for (uint32_t n = 0; n < symbols; ++n) total_count += (symbol_count[n] = (symbol_count[n] + 1) >> 1);
    }
    uint32_t sum = 0, s = 0;
    const uint32_t scale = 0x80000000u / total_count;
    for (uint32_t k = 0; k < symbols; ++k) {
      distribution[k] = (scale * sum) >> (31 - kSymLengthShift);
      sum += symbol_count[k];
      if (table_size)
        for (const uint32_t w = distribution[k] >> table_shift; s < w;) table[++s] = k - 1;
    }
    if (table_size) {
      table[0] = 0;
      while (s <= table_size) table[++s] = symbols - 1;
    }
    update_cycle = std::min<uint32_t>((5 * update_cycle) >> 2, (symbols + 6) << 3);
    symbols_until_update = update_cycle;
  }
};

class ArithDecoder {
 public:
  Bytes* in = nullptr;
  bool bad = false;  // a raw read gave an impossible value

  void init(Bytes& bytes) {
    in = &bytes;
    length = kMaxLength;
    value = uint32_t(in->get()) << 24;
    value |= uint32_t(in->get()) << 16;
    value |= uint32_t(in->get()) << 8;
    value |= uint32_t(in->get());
  }
  bool damaged() const { return bad || (in && in->overrun); }

  uint32_t bit(BitModel& m) {
    const uint32_t x = m.bit_0_prob * (length >> kBitLengthShift);
    const uint32_t sym = value >= x;
    if (sym == 0) {
      length = x;
      ++m.bit_0_count;
    } else {
      value -= x;
      length -= x;
    }
    if (length < kMinLength) renorm();
    if (--m.bits_until_update == 0) m.update();
    return sym;
  }

  uint32_t symbol(SymbolModel& m) {
    uint32_t sym = 0, x = 0, y = length;
    length >>= kSymLengthShift;
    if (m.table_size) {
      const uint32_t dv = value / length;
      // A damaged stream can put the value past the interval: the table is only read inside it.
      const uint32_t t = std::min(dv >> m.table_shift, m.table_size);
      sym = m.table[t];
      uint32_t n = m.table[t + 1] + 1;
      while (n > sym + 1) {
        const uint32_t k = (sym + n) >> 1;
        if (m.distribution[k] > dv) n = k;
        else sym = k;
      }
      x = m.distribution[sym] * length;
      if (sym != m.symbols - 1) y = m.distribution[sym + 1] * length;
    } else {
      uint32_t n = m.symbols, k = n >> 1;
      do {
        const uint32_t z = length * m.distribution[k];
        if (z > value) {
          n = k;
          y = z;
        } else {
          sym = k;
          x = z;
        }
      } while ((k = (sym + n) >> 1) != sym);
    }
    value -= x;
    length = y - x;
    if (length < kMinLength) renorm();
    ++m.symbol_count[sym];
    if (--m.symbols_until_update == 0) m.update();
    return sym;
  }

  uint32_t raw_bits(uint32_t bits) {  // 1-32 bits, uncoded
    if (bits > 19) {
      const uint32_t low = raw_bits(16);
      return raw_bits(bits - 16) << 16 | low;
    }
    const uint32_t sym = value / (length >>= bits);
    value -= length * sym;
    if (length < kMinLength) renorm();
    if (sym >= (1u << bits)) bad = true;
    return sym;
  }
  uint32_t raw_u32() {
    const uint32_t low = raw_bits(16);
    return raw_bits(16) << 16 | low;
  }

 private:
  uint32_t value = 0, length = 0;
  void renorm() {
    do {
      value = (value << 8) | in->get();
    } while ((length <<= 8) < kMinLength);
  }
};

// An integer coded as a corrector to a prediction: first the corrector's bit length k (one model per
// context), then its value (exactly for k <= bits_high, else the high bits modelled and the rest raw).
class IntegerDecoder {
 public:
  explicit IntegerDecoder(uint32_t bits = 16, uint32_t contexts = 1, uint32_t bits_high = 8)
      : bits_high_(bits_high) {
    if (bits && bits < 32) {
      corr_bits_ = bits;
      corr_range_ = 1u << bits;
      corr_min_ = -int32_t(corr_range_ / 2);
    } else {
      corr_bits_ = 32;
      corr_range_ = 0;
      corr_min_ = INT32_MIN;
    }
    for (uint32_t i = 0; i < contexts; ++i) m_bits_.emplace_back(corr_bits_ + 1);
    m_corr_.emplace_back(2);  // index 0 unused: k = 0 has its bit model
    for (uint32_t i = 1; i <= corr_bits_; ++i) m_corr_.emplace_back(1u << std::min(i, bits_high_));
  }
  void init() {
    for (auto& m : m_bits_) m.init();
    corr0_.init();
    for (auto& m : m_corr_) m.init();
  }
  int32_t decompress(ArithDecoder& d, int32_t pred, uint32_t context = 0) {
    int64_t real = int64_t(pred) + corrector(d, m_bits_[context]);
    if (corr_range_) {
      if (real < 0) real += corr_range_;
      else if (real >= int64_t(corr_range_)) real -= corr_range_;
    }
    return wrap_i32(real);
  }
  uint32_t k() const { return k_; }

 private:
  uint32_t bits_high_, corr_bits_, corr_range_;
  int32_t corr_min_;
  uint32_t k_ = 0;
  std::vector<SymbolModel> m_bits_, m_corr_;
  BitModel corr0_;

  int32_t corrector(ArithDecoder& d, SymbolModel& m_bits) {
    k_ = d.symbol(m_bits);
    if (k_ == 0) return int32_t(d.bit(corr0_));
    if (k_ >= 32) return corr_min_;
    int64_t c;
    if (k_ <= bits_high_) {
      c = d.symbol(m_corr_[k_]);
    } else {
      const uint32_t k1 = k_ - bits_high_;
      const uint32_t high = d.symbol(m_corr_[k_]);
      c = int64_t(uint64_t(high) << k1 | d.raw_bits(k1));
    }
    if (c >= (int64_t(1) << (k_ - 1))) c += 1;
    else c -= (int64_t(1) << k_) - 1;
    return wrap_i32(c);
  }
};

}  // namespace skyreg::dataset::laz
