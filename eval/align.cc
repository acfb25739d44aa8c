#include "eval/align.h"

#include <Eigen/LU>
#include <Eigen/SVD>

#include <stdexcept>
#include <string>

namespace rdvo::eval {

Sim3Transform UmeyamaAlignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                               bool with_scale) {
  if (src.size() != dst.size())
    throw std::invalid_argument("Umeyama alignment: " + std::to_string(src.size()) + " source points but " +
                                std::to_string(dst.size()) + " target points");
  if (src.size() < 3) throw std::invalid_argument("Umeyama alignment needs at least 3 points");
  const double n = static_cast<double>(src.size());
  Eigen::Vector3d mean_src = Eigen::Vector3d::Zero(), mean_dst = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < src.size(); ++i) {
    mean_src += src[i];
    mean_dst += dst[i];
  }
  mean_src /= n;
  mean_dst /= n;
  double sigma_src = 0;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < src.size(); ++i) {
    const Eigen::Vector3d a = src[i] - mean_src, b = dst[i] - mean_dst;
    sigma_src += a.squaredNorm();
    cov += b * a.transpose();
  }
  sigma_src /= n;
  cov /= n;
  if (!(sigma_src > 0)) throw std::invalid_argument("Umeyama alignment: all source points coincide");
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) S(2, 2) = -1;
  Sim3Transform out;
  out.R = svd.matrixU() * S * svd.matrixV().transpose();
  out.scale = with_scale ? (svd.singularValues().asDiagonal() * S).trace() / sigma_src : 1.0;
  out.t = mean_dst - out.scale * out.R * mean_src;
  return out;
}

double LeastSquaresScale(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  if (src.size() != dst.size() || src.empty())
    throw std::invalid_argument("scale alignment needs equal, non-empty point sets (got " +
                                std::to_string(src.size()) + " and " + std::to_string(dst.size()) + ")");
  double num = 0, den = 0;
  for (size_t i = 0; i < src.size(); ++i) {
    num += src[i].dot(dst[i]);
    den += src[i].squaredNorm();
  }
  if (!(den > 0)) throw std::invalid_argument("scale alignment: all predicted positions are zero");
  return num / den;
}

}  // namespace rdvo::eval
