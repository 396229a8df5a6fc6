// Ceres peer of the `pose-graph` runner: same g2o reader semantics and the same edge
// convention as factors::pose_graph (the g2o / GTSAM one):
//   SE(3): e = [ R̃ᵀ (R_aᵀ (p_b − p_a) − p̃) ; 2·vec(q̃⁻¹ ⊗ q_a⁻¹ ⊗ q_b) ] (w ≥ 0), r = U·e, UᵀU = Λ
//   SE(2): e = [ R(θ̃)ᵀ (R(θ_a)ᵀ (p_b − p_a) − p̃) ; wrap(θ_b − θ_a − θ̃) ],     r = U·e
// (Ceres' own pose_graph_3d example omits R̃ᵀ and whitens with L instead of U; both change the
// optimum for anisotropic information.) Autodiff, SPARSE_NORMAL_CHOLESKY, the lowest id (or
// the FIXed vertices) held constant.
//
// usage: ceres_pose_graph FILE.g2o [--max-iterations N] [--threads T] [--out OUT.g2o]
// prints one JSON object on stdout.
#include <ceres/ceres.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

struct Edge {
  int a, b;
  double meas[7];
  Eigen::Matrix<double, 6, 6> info;
};

template <typename T>
T NormalizeAngle(const T& a) {
  const T two_pi(2.0 * M_PI);
  return a - two_pi * ceres::floor((a + T(M_PI)) / two_pi);
}

struct Se3Cost {
  Eigen::Vector3d p;
  Eigen::Quaterniond q;
  Eigen::Matrix<double, 6, 6> sqrt_info;
  template <typename T>
  bool operator()(const T* pa, const T* qa_, const T* pb, const T* qb_, T* res) const {
    Eigen::Map<const Eigen::Matrix<T, 3, 1>> p_a(pa), p_b(pb);
    Eigen::Map<const Eigen::Quaternion<T>> q_a(qa_), q_b(qb_);
    Eigen::Quaternion<T> qa_inv = q_a.conjugate();
    Eigen::Matrix<T, 3, 1> local = qa_inv * (p_b - p_a) - p.template cast<T>();
    Eigen::Matrix<T, 3, 1> et = q.conjugate().template cast<T>() * local;
    Eigen::Quaternion<T> qe = q.conjugate().template cast<T>() * qa_inv * q_b;
    T s = qe.w() < T(0) ? T(-1) : T(1);
    Eigen::Matrix<T, 6, 1> e;
    e << et, T(2.0) * s * qe.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(res);
    r = sqrt_info.template cast<T>() * e;
    return true;
  }
};

struct Se2Cost {
  double x, y, th;
  Eigen::Matrix3d sqrt_info;
  template <typename T>
  bool operator()(const T* a, const T* ta, const T* b, const T* tb, T* res) const {
    T ca = ceres::cos(*ta), sa = ceres::sin(*ta);
    T dx = b[0] - a[0], dy = b[1] - a[1];
    T lx = ca * dx + sa * dy - T(x), ly = -sa * dx + ca * dy - T(y);
    double cm = std::cos(th), sm = std::sin(th);
    Eigen::Matrix<T, 3, 1> e;
    e << T(cm) * lx + T(sm) * ly, T(-sm) * lx + T(cm) * ly, NormalizeAngle(*tb - *ta - T(th));
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(res);
    r = sqrt_info.template cast<T>() * e;
    return true;
  }
};

class AngleManifold : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 1; }
  int TangentSize() const override { return 1; }
  bool Plus(const double* x, const double* d, double* y) const override {
    y[0] = NormalizeAngle(x[0] + d[0]);
    return true;
  }
  bool PlusJacobian(const double*, double* j) const override {
    j[0] = 1.0;
    return true;
  }
  bool Minus(const double* y, const double* x, double* d) const override {
    d[0] = NormalizeAngle(y[0] - x[0]);
    return true;
  }
  bool MinusJacobian(const double*, double* j) const override {
    j[0] = 1.0;
    return true;
  }
};

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: ceres_pose_graph FILE.g2o [--max-iterations N] [--threads T] [--out F]\n";
    return 2;
  }
  std::string file = argv[1], out;
  int max_it = 100, threads = 1;
  for (int i = 2; i + 1 < argc; i += 2) {
    std::string k = argv[i];
    if (k == "--max-iterations") max_it = std::atoi(argv[i + 1]);
    else if (k == "--threads") threads = std::atoi(argv[i + 1]);
    else if (k == "--out") out = argv[i + 1];
  }
  std::ifstream in(file);
  if (!in) {
    std::cerr << file << ": cannot open\n";
    return 1;
  }
  bool is3d = false;
  std::map<int, std::vector<double>> v;  // 2-D: x y θ; 3-D: x y z qx qy qz qw
  std::vector<Edge> edges;
  std::vector<std::string> edge_lines;
  std::set<int> fixed;
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    std::istringstream ss(line);
    std::string tag;
    if (!(ss >> tag) || tag[0] == '#') continue;
    if (tag == "VERTEX_SE2") {
      int id; std::vector<double> x(3);
      ss >> id >> x[0] >> x[1] >> x[2];
      v[id] = x;
    } else if (tag == "VERTEX_SE3:QUAT") {
      is3d = true;
      int id; std::vector<double> x(7);
      ss >> id;
      for (auto& c : x) ss >> c;
      v[id] = x;
    } else if (tag == "EDGE_SE2" || tag == "EDGE_SE3:QUAT") {
      Edge e;
      int n = tag == "EDGE_SE2" ? 3 : 6;
      is3d = n == 6;
      ss >> e.a >> e.b;
      for (int k = 0; k < (n == 3 ? 3 : 7); ++k) ss >> e.meas[k];
      e.info.setZero();
      for (int r = 0; r < n; ++r)
        for (int c = r; c < n; ++c) {
          ss >> e.info(r, c);
          e.info(c, r) = e.info(r, c);
        }
      if (!ss) {
        std::cerr << file << ":" << lineno << ": malformed edge\n";
        return 1;
      }
      edges.push_back(e);
      edge_lines.push_back(line);
    } else if (tag == "FIX") {
      int id;
      while (ss >> id) fixed.insert(id);
    }
  }
  std::set<int> nodes;
  for (auto& e : edges) { nodes.insert(e.a); nodes.insert(e.b); }
  for (int id : nodes)
    if (!v.count(id)) {
      std::cerr << file << ": vertex " << id << " has no initial value\n";
      return 1;
    }
  // Storage: 3-D p[3] + q (Eigen order x y z w); 2-D p[2] + θ.
  std::map<int, std::vector<double>> pos, rot;
  for (int id : nodes) {
    auto& x = v[id];
    if (is3d) {
      pos[id] = {x[0], x[1], x[2]};
      double n = std::sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6]);
      rot[id] = {x[3] / n, x[4] / n, x[5] / n, x[6] / n};
    } else {
      pos[id] = {x[0], x[1]};
      rot[id] = {x[2]};
    }
  }
  ceres::Problem problem;
  ceres::Manifold* qm = new ceres::EigenQuaternionManifold;
  ceres::Manifold* am = new AngleManifold;
  for (auto& e : edges) {
    if (is3d) {
      Se3Cost* c = new Se3Cost;
      c->p = Eigen::Vector3d(e.meas[0], e.meas[1], e.meas[2]);
      c->q = Eigen::Quaterniond(e.meas[6], e.meas[3], e.meas[4], e.meas[5]).normalized();
      c->sqrt_info = e.info.llt().matrixU();
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Se3Cost, 6, 3, 4, 3, 4>(c), nullptr,
                               pos[e.a].data(), rot[e.a].data(), pos[e.b].data(), rot[e.b].data());
    } else {
      Se2Cost* c = new Se2Cost;
      c->x = e.meas[0]; c->y = e.meas[1]; c->th = e.meas[2];
      Eigen::Matrix3d info = e.info.topLeftCorner<3, 3>();
      c->sqrt_info = info.llt().matrixU();
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Se2Cost, 3, 2, 1, 2, 1>(c), nullptr,
                               pos[e.a].data(), rot[e.a].data(), pos[e.b].data(), rot[e.b].data());
    }
  }
  for (int id : nodes) problem.SetManifold(rot[id].data(), is3d ? qm : am);
  std::vector<int> gauge;
  for (int id : fixed) if (nodes.count(id)) gauge.push_back(id);
  if (gauge.empty()) gauge.push_back(*nodes.begin());
  for (int id : gauge) {
    problem.SetParameterBlockConstant(pos[id].data());
    problem.SetParameterBlockConstant(rot[id].data());
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.max_num_iterations = max_it;
  options.num_threads = threads;
  ceres::Solver::Summary summary;
  auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(options, &problem, &summary);
  double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cerr << summary.FullReport() << "\n";
  if (!out.empty()) {
    std::ofstream o(out);
    o << std::setprecision(17);
    for (int id : nodes) {
      if (is3d)
        o << "VERTEX_SE3:QUAT " << id << " " << pos[id][0] << " " << pos[id][1] << " " << pos[id][2] << " "
          << rot[id][0] << " " << rot[id][1] << " " << rot[id][2] << " " << rot[id][3] << "\n";
      else
        o << "VERTEX_SE2 " << id << " " << pos[id][0] << " " << pos[id][1] << " " << rot[id][0] << "\n";
    }
    for (auto& l : edge_lines) o << l << "\n";
  }
  std::cout << std::setprecision(10) << "{\"file\": \"" << file << "\", \"num_poses\": " << nodes.size()
            << ", \"num_edges\": " << edges.size() << ", \"initial_cost\": " << summary.initial_cost
            << ", \"final_cost\": " << summary.final_cost
            << ", \"iterations\": " << summary.iterations.size() - 1
            << ", \"solve_time_s\": " << summary.total_time_in_seconds << ", \"wall_time_s\": " << wall
            << ", \"termination\": \"" << ceres::TerminationTypeToString(summary.termination_type)
            << "\", \"threads\": " << threads << "}" << std::endl;
  return 0;
}
