// The PCL 1.13 side of `weldseam bench`: the same six kernel stages with the same fixed
// parameters (CONTRACTS.md section 2), and the paper's whole seam pipeline, on the same PCD
// files, one thread. Build and run: docs/bench/pcl/README.md.
//
//   pcl_bench stages REPEAT FILE.pcd...   one JSON row per (stage, cloud), weldseam bench's keys
//   pcl_bench paper  REPEAT FILE.pcd...   one JSON row per frame: the paper's pipeline, per stage
//                                         (the workpiece model from the file name: see model_for)
//
// Each (stage, cloud) runs once to warm up, then REPEAT times; rows give the median, minimum and
// maximum wall-clock milliseconds. Inputs that weldseam prepares outside its timing are prepared
// outside this one too (the voxelized cloud for cluster and centroid_shift, the normals for edges).
// PCL's sample consensus and Euclidean clustering cannot take NaN points, so those stages get the
// finite points, removed outside the timing (weldseam's own stages skip NaN inside theirs).

#include <pcl/common/centroid.h>
#include <pcl/features/integral_image_normal.h>
#include <pcl/features/normal_3d.h>
#include <pcl/features/organized_edge_detection.h>
#include <pcl/filters/extract_indices.h>
#include <pcl/filters/filter.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <string>
#include <vector>

using Point = pcl::PointXYZ;
using Cloud = pcl::PointCloud<Point>;
using Normals = pcl::PointCloud<pcl::Normal>;

// weldseam bench's fixed parameters (kernels/bench.py, CONTRACTS.md section 2)
constexpr float kLeaf = 0.005f;
constexpr double kRansacDistance = 0.005;
constexpr int kRansacIterations = 1000;
constexpr float kClusterTolerance = 0.008f;
constexpr int kClusterMinSize = 50;
constexpr float kDepthChange = 0.02f;
constexpr float kSmoothing = 10.0f;
constexpr float kShiftRadius = 0.01f;
// weldseam's EdgeParams defaults (kernels/edges.py): PCL's names and values
constexpr float kCannyLow = 0.4f, kCannyHigh = 1.1f, kDepthDiscontinuity = 0.02f;
constexpr int kMaxSearchNeighbors = 50;
// the paper's scene segmentation: planes removed before the workpiece's model is fitted
constexpr int kMaxScenePlanes = 4;        // the table, then floor and walls
constexpr double kScenePlaneShare = 0.2;  // a further plane must hold this share of the remaining voxels
constexpr double kWorkpieceNormalWeight = 0.02;  // SACSegmentationFromNormals' angle weight (rad -> m)

struct Timing {
  double median, min, max;
};

static Timing time_it(const std::function<long()>& run, int repeat, long* out_size) {
  *out_size = run();  // warm-up
  std::vector<double> ms;
  for (int i = 0; i < repeat; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    *out_size = run();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  size_t n = ms.size();
  double median = n % 2 ? ms[n / 2] : 0.5 * (ms[n / 2 - 1] + ms[n / 2]);
  return {median, ms.front(), ms.back()};
}

static std::string stem(const std::string& path) {
  size_t slash = path.find_last_of('/');
  std::string name = slash == std::string::npos ? path : path.substr(slash + 1);
  size_t dot = name.rfind(".pcd");
  return dot == std::string::npos ? name : name.substr(0, dot);
}

static Cloud::Ptr finite_points(const Cloud::Ptr& cloud) {
  Cloud::Ptr out(new Cloud);
  std::vector<int> kept;
  pcl::removeNaNFromPointCloud(*cloud, *out, kept);
  return out;
}

static Cloud::Ptr voxelize(const Cloud::Ptr& cloud) {
  Cloud::Ptr out(new Cloud);
  pcl::VoxelGrid<Point> grid;
  grid.setLeafSize(kLeaf, kLeaf, kLeaf);
  grid.setInputCloud(cloud);
  grid.filter(*out);
  return out;
}

static pcl::PointIndices::Ptr plane_inliers(const Cloud::Ptr& cloud, pcl::ModelCoefficients* coefficients) {
  pcl::SACSegmentation<Point> seg;
  seg.setOptimizeCoefficients(true);
  seg.setModelType(pcl::SACMODEL_PLANE);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setDistanceThreshold(kRansacDistance);
  seg.setMaxIterations(kRansacIterations);
  seg.setInputCloud(cloud);
  pcl::PointIndices::Ptr inliers(new pcl::PointIndices);
  seg.segment(*inliers, *coefficients);
  return inliers;
}

static std::vector<pcl::PointIndices> clusters_of(const Cloud::Ptr& cloud) {
  pcl::search::KdTree<Point>::Ptr tree(new pcl::search::KdTree<Point>);
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<Point> ec;
  ec.setClusterTolerance(kClusterTolerance);
  ec.setMinClusterSize(kClusterMinSize);
  ec.setMaxClusterSize(std::numeric_limits<int>::max());
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  return clusters;
}

static Normals::Ptr organized_normals(const Cloud::Ptr& cloud) {
  pcl::IntegralImageNormalEstimation<Point, pcl::Normal> ne;
  ne.setNormalEstimationMethod(ne.COVARIANCE_MATRIX);
  ne.setMaxDepthChangeFactor(kDepthChange);
  ne.setNormalSmoothingSize(kSmoothing);
  ne.setDepthDependentSmoothing(true);
  ne.setInputCloud(cloud);
  Normals::Ptr normals(new Normals);
  ne.compute(*normals);
  return normals;
}

static pcl::PointCloud<pcl::Label> organized_edges(const Cloud::Ptr& cloud, const Normals::Ptr& normals,
                                                   std::vector<pcl::PointIndices>* labels) {
  pcl::OrganizedEdgeFromNormals<Point, pcl::Normal, pcl::Label> oed;
  oed.setInputNormals(normals);
  oed.setInputCloud(cloud);
  oed.setDepthDisconThreshold(kDepthDiscontinuity);
  oed.setMaxSearchNeighbors(kMaxSearchNeighbors);
  oed.setHCCannyLowThreshold(kCannyLow);
  oed.setHCCannyHighThreshold(kCannyHigh);
  oed.setEdgeType(oed.EDGELABEL_NAN_BOUNDARY | oed.EDGELABEL_OCCLUDING | oed.EDGELABEL_OCCLUDED |
                  oed.EDGELABEL_HIGH_CURVATURE);
  pcl::PointCloud<pcl::Label> label_image;
  oed.compute(label_image, *labels);
  return label_image;
}

// The paper's edge cue: the centroid of each query's neighbours within kShiftRadius, and its shift.
static long centroid_shifts(const Cloud::Ptr& targets, const Cloud& queries, std::vector<Eigen::Vector3f>* shifts) {
  pcl::search::KdTree<Point> tree;
  tree.setInputCloud(targets);
  std::vector<int> idx;
  std::vector<float> d2;
  shifts->resize(queries.size());
  long found = 0;
  for (size_t i = 0; i < queries.size(); ++i) {
    Eigen::Vector3f c = Eigen::Vector3f::Zero();
    int n = tree.radiusSearch(queries[i], kShiftRadius, idx, d2);
    for (int j = 0; j < n; ++j) c += (*targets)[idx[j]].getVector3fMap();
    (*shifts)[i] = n > 0 ? Eigen::Vector3f(c / float(n) - queries[i].getVector3fMap()) : Eigen::Vector3f::Zero();
    found += n > 0;
  }
  return found;
}

static void print_row(const char* stage, const std::string& cloud, size_t n_points, const Timing& t, long out_size,
                      int repeat) {
  std::printf(
      "{\"stage\": \"%s\", \"cloud\": \"%s\", \"n_points\": %zu, \"device\": \"pcl-1.13-cpu\", \"repeat\": %d, "
      "\"ms_median\": %.3f, \"ms_min\": %.3f, \"ms_max\": %.3f, \"out_size\": %ld, \"mpts_per_s\": %.2f}\n",
      stage, cloud.c_str(), n_points, repeat, t.median, t.min, t.max, out_size, n_points / (t.median * 1e3));
  std::fflush(stdout);
}

static void bench_stages(const std::string& path, int repeat) {
  Cloud::Ptr cloud(new Cloud);
  if (pcl::io::loadPCDFile(path, *cloud) < 0) std::exit(2);
  const std::string name = stem(path);
  const bool organized = cloud->height > 1;
  long out = 0;
  Timing t = time_it([&] { return long(voxelize(cloud)->size()); }, repeat, &out);
  print_row("voxel", name, cloud->size(), t, out, repeat);

  Cloud::Ptr finite = finite_points(cloud);
  t = time_it([&] { pcl::ModelCoefficients c; return long(plane_inliers(finite, &c)->indices.size()); }, repeat, &out);
  print_row("ransac_plane", name, cloud->size(), t, out, repeat);

  Cloud::Ptr voxels = voxelize(cloud);
  t = time_it([&] { return long(clusters_of(voxels).size()); }, repeat, &out);
  print_row("cluster", name, voxels->size(), t, out, repeat);

  if (organized) {
    t = time_it([&] {
      Normals::Ptr n = organized_normals(cloud);
      long valid = 0;
      for (const auto& p : *n) valid += std::isfinite(p.normal_x);
      return valid;
    }, repeat, &out);
    print_row("normals", name, cloud->size(), t, out, repeat);

    Normals::Ptr normals = organized_normals(cloud);
    t = time_it([&] {
      std::vector<pcl::PointIndices> labels;
      pcl::PointCloud<pcl::Label> image = organized_edges(cloud, normals, &labels);
      long marked = 0;
      for (const auto& l : image) marked += l.label != 0;
      return marked;
    }, repeat, &out);
    print_row("edges", name, cloud->size(), t, out, repeat);
  }

  std::vector<Eigen::Vector3f> shifts;
  t = time_it([&] { centroid_shifts(voxels, *voxels, &shifts); return long(voxels->size()); }, repeat, &out);
  print_row("centroid_shift", name, voxels->size(), t, out, repeat);
}

// The paper's pipeline ("Extraction of Weld Seam in 3D Point Clouds for Real Time Welding Using 5 DOF
// Robotic Arm"), written with PCL as the paper describes it:
//   branch 1 (voxel cloud): voxel grid; RANSAC removes the support plane; RANSAC fits the workpiece's
//     model to the rest (normals by a 20-neighbour kd-tree search, as SACSegmentationFromNormals needs);
//     Euclidean clustering splits its inliers; the two largest clusters are the halves, centroids c_a, c_b;
//   branch 2 (organized cloud): integral-image normals; OrganizedEdgeFromNormals' high-curvature edges;
//     the edges within kShiftRadius of half a (radius search); each one's neighbour-centroid shift among
//     the workpiece's voxels; the seam: edges whose centroid shifts away from c_b by more than
//     kShiftRadius / 4 (the rim that faces the other half has its neighbours on one side only).
struct PaperResult {
  std::map<std::string, double> stage_ms;
  long seam_points = 0;
};

// The workpiece's model, given to PCL rather than searched for: a cylinder (the paper's workpiece) unless
// the frame's name says sphere or plates / fillet / lap. Trying all three models, as weldseam's RANSAC
// stage does, costs PCL 1.7-4.0 s a frame here (1000 iterations for each model that does not fit), so
// the baseline takes the cheaper, oracle choice: its figures are a lower bound on the paper's pipeline.
static int model_for(const std::string& name) {
  if (name.find("sphere") != std::string::npos) return pcl::SACMODEL_NORMAL_SPHERE;
  for (const char* flat : {"plates", "fillet", "lap"})
    if (name.find(flat) != std::string::npos) return pcl::SACMODEL_NORMAL_PLANE;
  return pcl::SACMODEL_CYLINDER;
}

static PaperResult paper_pipeline(const Cloud::Ptr& cloud, int model) {
  PaperResult r;
  auto t = std::chrono::steady_clock::now();
  auto lap = [&](const char* stage) {
    auto now = std::chrono::steady_clock::now();
    r.stage_ms[stage] += std::chrono::duration<double, std::milli>(now - t).count();
    t = now;
  };
  Cloud::Ptr voxels = voxelize(cloud);
  lap("voxel");

  // The support plane, then any other plane holding a large share of what is left (floor, walls)
  Cloud::Ptr rest = voxels;
  for (int plane = 0; plane < kMaxScenePlanes && rest->size() >= 3; ++plane) {
    pcl::ModelCoefficients coefficients;
    pcl::PointIndices::Ptr inliers = plane_inliers(rest, &coefficients);
    if (plane > 0 && inliers->indices.size() < kScenePlaneShare * rest->size()) break;
    Cloud::Ptr left(new Cloud);
    pcl::ExtractIndices<Point> extract;
    extract.setInputCloud(rest);
    extract.setIndices(inliers);
    extract.setNegative(true);
    extract.filter(*left);
    rest = left;
  }
  lap("support_plane");

  Cloud::Ptr workpiece(new Cloud);
  if (rest->size() >= 3) {
    pcl::search::KdTree<Point>::Ptr tree(new pcl::search::KdTree<Point>);
    pcl::NormalEstimation<Point, pcl::Normal> ne;
    ne.setSearchMethod(tree);
    ne.setKSearch(20);
    ne.setInputCloud(rest);
    Normals::Ptr rest_normals(new Normals);
    ne.compute(*rest_normals);
    pcl::PointIndices::Ptr best(new pcl::PointIndices);
    {
      pcl::SACSegmentationFromNormals<Point, pcl::Normal> seg;
      seg.setOptimizeCoefficients(true);
      seg.setModelType(model);
      seg.setMethodType(pcl::SAC_RANSAC);
      seg.setNormalDistanceWeight(kWorkpieceNormalWeight);
      seg.setDistanceThreshold(kRansacDistance);
      seg.setMaxIterations(kRansacIterations);
      seg.setRadiusLimits(0.01, 0.3);
      seg.setInputCloud(rest);
      seg.setInputNormals(rest_normals);
      pcl::PointIndices::Ptr inliers(new pcl::PointIndices);
      pcl::ModelCoefficients coefficients;
      seg.segment(*inliers, coefficients);
      best = inliers;
    }
    pcl::ExtractIndices<Point> extract;
    extract.setInputCloud(rest);
    extract.setIndices(best);
    extract.setNegative(false);
    extract.filter(*workpiece);
  }
  lap("workpiece_model");

  std::vector<pcl::PointIndices> clusters;
  if (workpiece->size() >= size_t(kClusterMinSize)) clusters = clusters_of(workpiece);
  std::sort(clusters.begin(), clusters.end(),
            [](const auto& a, const auto& b) { return a.indices.size() > b.indices.size(); });
  lap("clusters");

  // branch 2 does not depend on branch 1: it runs on every frame
  Normals::Ptr normals = organized_normals(cloud);
  lap("normals");
  std::vector<pcl::PointIndices> labels;
  organized_edges(cloud, normals, &labels);
  lap("edges");
  if (clusters.size() < 2) return r;
  Eigen::Vector4f ca, cb;
  pcl::compute3DCentroid(*workpiece, clusters[0], ca);
  pcl::compute3DCentroid(*workpiece, clusters[1], cb);
  Cloud::Ptr half_a(new Cloud);
  pcl::copyPointCloud(*workpiece, clusters[0], *half_a);
  lap("centroids");

  Cloud edges_near_a;
  {
    pcl::search::KdTree<Point> tree;
    tree.setInputCloud(half_a);
    std::vector<int> idx;
    std::vector<float> d2;
    for (int i : labels[3].indices) {  // labels[3]: EDGELABEL_HIGH_CURVATURE
      const Point& p = (*cloud)[i];
      if (tree.radiusSearch(p, kShiftRadius, idx, d2, 1) > 0) edges_near_a.push_back(p);
    }
  }
  lap("radius_search");

  std::vector<Eigen::Vector3f> shifts;
  centroid_shifts(workpiece, edges_near_a, &shifts);
  Eigen::Vector3f towards_b = (cb - ca).head<3>().normalized();
  for (const auto& s : shifts) r.seam_points += s.norm() > kShiftRadius / 4 && s.dot(towards_b) < 0;
  lap("centroid_shift");
  return r;
}

static void bench_paper(const std::string& path, int repeat) {
  Cloud::Ptr cloud(new Cloud);
  if (pcl::io::loadPCDFile(path, *cloud) < 0) std::exit(2);
  const int model = model_for(stem(path));
  paper_pipeline(cloud, model);  // warm-up
  std::vector<double> totals;
  std::map<std::string, std::vector<double>> stages;
  long seam = 0;
  for (int i = 0; i < repeat; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    PaperResult r = paper_pipeline(cloud, model);
    totals.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    for (const auto& [k, v] : r.stage_ms) stages[k].push_back(v);
    seam = r.seam_points;
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  };
  std::sort(totals.begin(), totals.end());
  std::printf("{\"stage\": \"paper_pipeline\", \"cloud\": \"%s\", \"n_points\": %zu, \"device\": \"pcl-1.13-cpu\", "
              "\"repeat\": %d, \"ms_median\": %.3f, \"ms_min\": %.3f, \"ms_max\": %.3f, \"out_size\": %ld, "
              "\"stages_ms\": {",
              stem(path).c_str(), cloud->size(), repeat, median(totals), totals.front(), totals.back(), seam);
  const char* sep = "";
  for (const auto& [k, v] : stages) {
    std::printf("%s\"%s\": %.3f", sep, k.c_str(), median(v));
    sep = ", ";
  }
  std::printf("}}\n");
  std::fflush(stdout);
}

int main(int argc, char** argv) {
  if (argc < 4 || (std::string(argv[1]) != "stages" && std::string(argv[1]) != "paper")) {
    std::fprintf(stderr, "usage: pcl_bench stages|paper REPEAT FILE.pcd...\n");
    return 2;
  }
  pcl::console::setVerbosityLevel(pcl::console::L_ERROR);
  const int repeat = std::max(1, std::atoi(argv[2]));
  for (int i = 3; i < argc; ++i) {
    if (std::string(argv[1]) == "stages") bench_stages(argv[i], repeat);
    else bench_paper(argv[i], repeat);
  }
  return 0;
}
