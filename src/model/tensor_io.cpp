#include "skyreg/model/tensor_io.hpp"

#include <cstring>

#include "skyreg/core/error.hpp"
#include "skyreg/io/safetensors.hpp"

namespace skyreg::model {

torch::Tensor to_tensor(const io::NdArray& a) {
  if (!io::dtype_is_float(a.dtype)) {
    std::vector<int64_t> v(a.numel());
    for (size_t i = 0; i < v.size(); ++i) v[i] = int64_t(a.at_f64(i));
    return torch::from_blob(v.data(), a.shape, torch::kLong).clone();
  }
  if (a.dtype == io::DType::F64) {
    std::vector<double> v = a.to_f64();
    return torch::from_blob(v.data(), a.shape, torch::kFloat64).clone();
  }
  std::vector<float> v = a.to_f32();
  return torch::from_blob(v.data(), a.shape, torch::kFloat32).clone();
}

io::NdArray to_ndarray(const torch::Tensor& t) {
  const torch::Tensor c = t.detach().to(torch::kCPU).contiguous();
  std::vector<int64_t> shape(c.sizes().begin(), c.sizes().end());
  if (c.is_floating_point()) {
    const torch::Tensor f = c.to(torch::kFloat32);
    io::NdArray a(io::DType::F32, shape);
    std::memcpy(a.bytes.data(), f.data_ptr<float>(), a.bytes.size());
    return a;
  }
  const torch::Tensor l = c.to(torch::kLong);
  io::NdArray a(io::DType::I64, shape);
  std::memcpy(a.bytes.data(), l.data_ptr<int64_t>(), a.bytes.size());
  return a;
}

SafetensorsTensors read_safetensors_tensors(const std::string& path) {
  const io::SafetensorsReader r(path);
  SafetensorsTensors out;
  out.metadata = r.metadata();
  for (const std::string& k : r.keys()) out.tensors[k] = to_tensor(r.read(k));
  return out;
}

void write_safetensors_tensors(const std::string& path, const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                               const std::map<std::string, std::string>& metadata) {
  std::vector<std::pair<std::string, io::NdArray>> arrays;
  for (const auto& [name, t] : tensors) arrays.emplace_back(name, to_ndarray(t));
  io::write_safetensors(path, arrays, metadata);
}

}  // namespace skyreg::model
