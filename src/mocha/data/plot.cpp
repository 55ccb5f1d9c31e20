#include "mocha/data/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

namespace {

std::vector<std::string> splitCsvLine(const std::string& line) {
  std::vector<std::string> cells;
  std::stringstream ss(line);
  std::string c;
  while (std::getline(ss, c, ',')) {
    if (!c.empty() && c.back() == '\r') c.pop_back();
    cells.push_back(c);
  }
  return cells;
}

double parseCell(const std::string& c) {
  if (c.empty()) return std::nan("");
  char* end = nullptr;
  const double v = std::strtod(c.c_str(), &end);
  return end && *end == '\0' ? v : std::nan("");
}

std::string escapeXml(const std::string& s) {
  std::string o;
  for (char ch : s) {
    if (ch == '<') o += "&lt;";
    else if (ch == '>') o += "&gt;";
    else if (ch == '&') o += "&amp;";
    else if (ch == '\'') o += "&apos;";
    else o += ch;
  }
  return o;
}

// Round tick positions (1, 2 or 5 times a power of ten) covering [lo, hi].
std::vector<double> niceTicks(double lo, double hi) {
  const double span = hi - lo;
  const double raw = span / 6, p = std::pow(10, std::floor(std::log10(raw)));
  const double step = raw / p < 1.5 ? p : raw / p < 3.5 ? 2 * p : raw / p < 7.5 ? 5 * p : 10 * p;
  std::vector<double> t;
  for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) t.push_back(std::abs(v) < 1e-12 * span ? 0 : v);
  return t;
}

std::string number(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

}  // namespace

CsvTable readCsvTable(const std::string& path) {
  std::ifstream in(path);
  if (!in) fail(path + ": cannot read the CSV file");
  std::string line;
  if (!std::getline(in, line) || line.empty()) fail(path + ": the CSV file has no header row");
  CsvTable t;
  t.names = splitCsvLine(line);
  for (const std::string& n : t.names) t.columns[n];
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const auto cells = splitCsvLine(line);
    for (size_t i = 0; i < t.names.size(); ++i) t.columns[t.names[i]].push_back(i < cells.size() ? parseCell(cells[i]) : std::nan(""));
  }
  return t;
}

bool writeLinePlot(const std::string& svg_path, const std::vector<Curve>& curves, const LinePlotOptions& o) {
  auto usable = [&](double x, double y) { return std::isfinite(x) && std::isfinite(y) && (!o.log_y || y > 0); };
  double x0 = 1e300, x1 = -1e300, lo = 1e300, hi = -1e300;
  for (const Curve& c : curves)
    for (size_t k = 0; k < std::min(c.x.size(), c.y.size()); ++k)
      if (usable(c.x[k], c.y[k])) {
        const double y = o.log_y ? std::log10(c.y[k]) : c.y[k];
        x0 = std::min(x0, c.x[k]), x1 = std::max(x1, c.x[k]);
        lo = std::min(lo, y), hi = std::max(hi, y);
      }
  if (x0 > x1) return false;
  if (x1 - x0 < 1e-12) x1 = x0 + 1;
  if (o.log_y) {
    lo = std::floor(lo);
    hi = std::max(std::ceil(hi), lo + 1);
  } else {
    if (hi - lo < 1e-12) hi = lo + 1;
    const double pad = 0.05 * (hi - lo);
    lo -= pad, hi += pad;
  }
  // The legend's column is as wide as its longest label (about 6.5 px a character at 12 px);
  // the plot area keeps its width.
  size_t longest = 0;
  for (const Curve& c : curves) longest = std::max(longest, c.label.size());
  const double L = 70, R = std::max(170.0, 6.5 * double(longest) + 20), T = 40, B = 50;
  const double W = o.width - 230 + R, H = o.height;
  auto px = [&](double x) { return L + (x - x0) / (x1 - x0) * (W - L - R); };
  auto py = [&](double y) { return T + (hi - (o.log_y ? std::log10(y) : y)) / (hi - lo) * (H - T - B); };
  static const char* colours[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};
  std::ostringstream s;
  s << "<svg xmlns='http://www.w3.org/2000/svg' width='" << W << "' height='" << H << "' font-family='sans-serif' font-size='12'>\n"
    << "<rect width='100%' height='100%' fill='white'/>\n<text x='" << L << "' y='24' font-size='15'>" << escapeXml(o.title) << "</text>\n";
  if (o.log_y) {
    for (double e = lo; e <= hi; e += 1)
      s << "<line x1='" << L << "' x2='" << W - R << "' y1='" << py(std::pow(10, e)) << "' y2='" << py(std::pow(10, e))
        << "' stroke='#ddd'/><text x='" << L - 8 << "' y='" << py(std::pow(10, e)) + 4 << "' text-anchor='end'>1e" << int(e) << "</text>\n";
  } else {
    for (double v : niceTicks(lo, hi))
      s << "<line x1='" << L << "' x2='" << W - R << "' y1='" << py(v) << "' y2='" << py(v) << "' stroke='#ddd'/><text x='" << L - 8
        << "' y='" << py(v) + 4 << "' text-anchor='end'>" << number(v) << "</text>\n";
  }
  for (double v : niceTicks(x0, x1))
    s << "<line x1='" << px(v) << "' x2='" << px(v) << "' y1='" << H - B << "' y2='" << H - B + 5 << "' stroke='#888'/><text x='" << px(v)
      << "' y='" << H - B + 18 << "' text-anchor='middle'>" << number(v) << "</text>\n";
  s << "<line x1='" << L << "' x2='" << W - R << "' y1='" << H - B << "' y2='" << H - B << "' stroke='#888'/>\n";
  s << "<text x='" << (L + W - R) / 2 << "' y='" << H - 8 << "' text-anchor='middle'>" << escapeXml(o.x_label) << "</text>\n";
  if (!o.y_label.empty())
    s << "<text transform='translate(16," << (T + H - B) / 2 << ") rotate(-90)' text-anchor='middle'>" << escapeXml(o.y_label) << "</text>\n";
  int c = 0;
  for (const Curve& cv : curves) {
    const char* col = colours[c % 10];
    std::ostringstream pts;
    int n = 0;
    for (size_t k = 0; k < std::min(cv.x.size(), cv.y.size()); ++k)
      if (usable(cv.x[k], cv.y[k])) {
        pts << px(cv.x[k]) << "," << py(cv.y[k]) << " ";
        ++n;
      }
    if (n == 0) continue;
    s << "<polyline fill='none' stroke='" << col << "' stroke-width='1.5' points='" << pts.str() << "'/>\n";
    if (n < 40) {  // few points (validations): mark them
      std::istringstream ps(pts.str());
      std::string p;
      while (ps >> p) {
        const size_t comma = p.find(',');
        s << "<circle cx='" << p.substr(0, comma) << "' cy='" << p.substr(comma + 1) << "' r='2.5' fill='" << col << "'/>\n";
      }
    }
    s << "<text x='" << W - R + 10 << "' y='" << T + 16 * c << "' fill='" << col << "'>" << escapeXml(cv.label) << "</text>\n";
    ++c;
  }
  s << "</svg>\n";
  writeFileAtomic(svg_path, s.str());
  return true;
}

}  // namespace mocha
