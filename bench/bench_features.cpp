// ALIKED on this machine's CPU, per stage (dense network, detection, descriptors) and per image
// size, with the keypoints found; the query sizes homography and pnp-dem detect on (512x384 and its
// 2x stretch, 1024x768) and a 1024x1024 reference tile. The image is the parity fixture's, scaled:
// the network's cost does not depend on the content, detection's and SDDH's on the keypoints.
//   bench_features [variant=aliked-n16rot] [repeats=3]
#include <chrono>
#include <cstdio>
#include <string>

#include <opencv2/imgproc.hpp>

#include "skyreg/features/aliked.hpp"
#include "skyreg/features/learned_detectors.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/model/runner.hpp"

using namespace skyreg;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  const std::string variant = argc > 1 ? argv[1] : "aliked-n16rot";
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 3;
  const features::Aliked& net = features::shared_aliked(variant);
  const cv::Mat tile = io::read_image_bgr(std::string(SKYREG_SOURCE_DIR) + "/tests/data/aliked/image_128x96.png");
  std::printf("%s, %d threads, best of %d\n%-10s %8s %8s %8s %8s %7s\n", variant.c_str(), torch::get_num_threads(),
              repeats, "size", "dense_s", "detect_s", "desc_s", "total_s", "kpts");
  for (const cv::Size size : {cv::Size(512, 384), cv::Size(512, 768), cv::Size(1024, 768), cv::Size(1024, 1024)}) {
    cv::Mat bgr, rgb;
    cv::resize(tile, bgr, size, 0, 0, cv::INTER_CUBIC);
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    const torch::Tensor image =
        torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8).permute({2, 0, 1}).unsqueeze(0).to(torch::kFloat32) / 255.0;
    double best[4] = {1e30, 1e30, 1e30, 1e30};
    int64_t n = 0;
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = Clock::now();
      const features::AlikedDense d = net.dense(image);
      const auto t1 = Clock::now();
      const features::AlikedKeypoints k = net.detect(d.score_map, {});
      const auto t2 = Clock::now();
      const torch::Tensor desc = net.describe(d, k.xy);
      const auto t3 = Clock::now();
      n = k.xy.size(0);
      const double s[4] = {std::chrono::duration<double>(t1 - t0).count(), std::chrono::duration<double>(t2 - t1).count(),
                           std::chrono::duration<double>(t3 - t2).count(), std::chrono::duration<double>(t3 - t0).count()};
      for (int i = 0; i < 4; ++i) best[i] = std::min(best[i], s[i]);
    }
    std::printf("%4dx%-5d %8.3f %8.3f %8.3f %8.3f %7lld\n", size.width, size.height, best[0], best[1], best[2], best[3],
                static_cast<long long>(n));
  }
  return 0;
}
