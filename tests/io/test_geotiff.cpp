// GeoTIFF through GDAL: round trip of bands, geotransform and CRS; pixel-centre convention; errors.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "skyreg/core/error.hpp"
#include "test_util.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"

using namespace skyreg::io;
namespace fs = std::filesystem;

namespace {
std::string tmp(const std::string& name) { return skyreg::test::temp_path("tif", name); }
GeoRaster sample(int depth) {
  GeoRaster r;
  r.width = 50;
  r.height = 40;
  r.geotransform = {445000.0, 0.5, 0.0, 4634000.0, 0.0, -0.5};
  r.has_geotransform = true;
  r.crs_wkt = "EPSG:32616";
  for (int b = 0; b < 3; ++b) {
    cv::Mat m(r.height, r.width, CV_64F);
    for (int y = 0; y < r.height; ++y)
      for (int x = 0; x < r.width; ++x) m.at<double>(y, x) = b * 50 + y * 0.25 + x;
    cv::Mat c;
    m.convertTo(c, depth);
    r.bands.push_back(c);
  }
  r.band_names = {"lat", "lon", "valid"};
  return r;
}
}  // namespace

TEST(GeoTiff, RoundTripBandsGeotransformCrs) {
  for (int depth : {CV_8U, CV_32F, CV_64F}) {
    const GeoRaster r = sample(depth);
    const std::string p = tmp("rt.tif");
    write_geotiff(p, r);
    const GeoRaster g = read_georeferenced(p);
    EXPECT_EQ(g.width, 50);
    EXPECT_EQ(g.height, 40);
    ASSERT_EQ(g.bands.size(), 3u);
    EXPECT_EQ(g.bands[0].depth(), depth);
    for (int b = 0; b < 3; ++b) EXPECT_EQ(cv::norm(g.bands[b], r.bands[b], cv::NORM_INF), 0.0);
    EXPECT_EQ(g.band_names[1], "lon");
    for (int i = 0; i < 6; ++i) EXPECT_EQ(g.geotransform[i], r.geotransform[i]);
    // The CRS survives: PROJ reads the written WKT as UTM 16N.
    const skyreg::geo::CrsTransform t(g.crs_wkt);
    EXPECT_NE(t.source_name().find("UTM zone 16N"), std::string::npos);
  }
}

TEST(GeoTiff, PixelCentreConvention) {
  const GeoRaster r = sample(CV_8U);
  const cv::Point2d c00 = r.pixel_center_to_crs(0, 0);
  EXPECT_DOUBLE_EQ(c00.x, 445000.25);  // the centre of pixel (0, 0) is half a pixel in from the corner
  EXPECT_DOUBLE_EQ(c00.y, 4633999.75);
  const cv::Point2d back = r.crs_to_pixel_center(c00.x, c00.y);
  EXPECT_NEAR(back.x, 0, 1e-9);
  EXPECT_NEAR(back.y, 0, 1e-9);
  const cv::Point2d q = r.crs_to_pixel_center(445010.0, 4633990.0);
  EXPECT_NEAR(q.x, 19.5, 1e-9);
  EXPECT_NEAR(q.y, 19.5, 1e-9);
}

TEST(GeoTiff, MissingGeoreferencingAndCorruptFilesAreClearErrors) {
  GeoRaster plain = sample(CV_8U);
  plain.crs_wkt.clear();
  plain.has_geotransform = false;
  const std::string p = tmp("plain.tif");
  write_geotiff(p, plain);
  EXPECT_TRUE(read_georaster(p).crs_wkt.empty());
  try {
    read_georeferenced(p);
    FAIL();
  } catch (const skyreg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("has no georeferencing"), std::string::npos);
  }
  const std::string bad = tmp("corrupt.tif");
  std::ofstream(bad, std::ios::binary) << "II*\0garbage that is not a tiff";
  EXPECT_THROW(read_georaster(bad), skyreg::Error);
  EXPECT_THROW(read_georaster(tmp("nope.tif")), skyreg::Error);
  EXPECT_THROW(read_image_bgr(bad), skyreg::Error);
}

TEST(Image, WriteReadPng) {
  cv::Mat img(20, 30, CV_8UC3, cv::Scalar(10, 200, 30));
  const std::string p = tmp("x.png");
  write_image(p, img);
  const cv::Mat back = read_image_bgr(p);
  EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0);
}

TEST(Image, JpegRoundTripIsLossyInProportionToQualityAndKeepsColourOrder) {
  // A smooth colour gradient with a sharp-edged square: JPEG keeps the colours, loses at the edges.
  cv::Mat img(48, 64, CV_8UC3);
  for (int v = 0; v < img.rows; ++v)
    for (int u = 0; u < img.cols; ++u) img.at<cv::Vec3b>(v, u) = cv::Vec3b(uchar(40 + u), uchar(200 - 2 * v), 30);
  img(cv::Rect(20, 12, 16, 16)).setTo(cv::Scalar(0, 0, 255));  // red in BGR
  const cv::Mat fine = jpeg_round_trip(img, 95), coarse = jpeg_round_trip(img, 20);
  ASSERT_EQ(fine.size(), img.size());
  ASSERT_EQ(fine.type(), CV_8UC3);
  const double e_fine = cv::norm(fine, img, cv::NORM_L1) / double(img.total() * 3),
               e_coarse = cv::norm(coarse, img, cv::NORM_L1) / double(img.total() * 3);
  EXPECT_GT(e_fine, 0.0);  // lossy
  EXPECT_LT(e_fine, 3.0);
  EXPECT_GT(e_coarse, 1.5 * e_fine);
  const cv::Vec3b centre = fine.at<cv::Vec3b>(20, 28);  // still red, not blue: channels not swapped
  EXPECT_GT(centre[2], 200);
  EXPECT_LT(centre[0], 50);
  EXPECT_EQ(cv::norm(jpeg_round_trip(img, 95), fine, cv::NORM_INF), 0.0);  // deterministic
  EXPECT_THROW(jpeg_round_trip(img, 0), skyreg::Error);
  EXPECT_THROW(jpeg_round_trip(cv::Mat(4, 4, CV_8U), 90), skyreg::Error);
}
