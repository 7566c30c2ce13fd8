/*
 * dicom_write.cpp - the DICOM writer of dicom_write.h, through GDCM.
 */
#include "dicom_write.h"

#include <gdcmAnonymizer.h>
#include <gdcmAttribute.h>
#include <gdcmImage.h>
#include <gdcmImageWriter.h>
#include <gdcmReader.h>
#include <gdcmTrace.h>
#include <gdcmUIDGenerator.h>
#include <gdcmWriter.h>

#include <cstdio>
#include <string>

extern "C" int dicom_write(const char *path, const dicom_slice *s)
{
	gdcm::ImageWriter w;
	gdcm::Image &im = w.GetImage();
	/* GDCM's warnings (a dataset it has not seen yet) are noise here. */
	gdcm::Trace::WarningOff();
	im.SetNumberOfDimensions(2);
	im.SetDimension(0, (unsigned)s->cols);
	im.SetDimension(1, (unsigned)s->rows);
	gdcm::PixelFormat pf(gdcm::PixelFormat::UINT8);
	if (s->bits == 16)
		pf = s->sign ? gdcm::PixelFormat::INT16
			     : gdcm::PixelFormat::UINT16;
	else if (s->sign)
		pf = gdcm::PixelFormat::INT8;
	im.SetPixelFormat(pf);
	im.SetPhotometricInterpretation(
	    gdcm::PhotometricInterpretation::MONOCHROME2);
	const size_t bytes =
	    (size_t)s->cols * (size_t)s->rows * (size_t)(s->bits / 8);
	gdcm::DataElement px(gdcm::Tag(0x7fe0, 0x0010));
	px.SetByteValue((const char *)s->pixels, (uint32_t)bytes);
	im.SetDataElement(px);
	im.SetOrigin(s->ipp);
	im.SetDirectionCosines(s->iop);
	/* GDCM's spacing is x (between columns), then y. */
	im.SetSpacing(0, s->spacing[1]);
	im.SetSpacing(1, s->spacing[0]);
	im.SetSlope(s->slope);
	im.SetIntercept(s->intercept);

	gdcm::File &f = w.GetFile();
	gdcm::DataSet &ds = f.GetDataSet();
	gdcm::Anonymizer an;
	an.SetFile(f);
	gdcm::UIDGenerator uid;
	an.Replace(gdcm::Tag(0x0008, 0x0016), "1.2.840.10008.5.1.4.1.1.2");
	an.Replace(gdcm::Tag(0x0008, 0x0018), uid.Generate());
	an.Replace(gdcm::Tag(0x0008, 0x0060), "CT");
	an.Replace(gdcm::Tag(0x0010, 0x0020), "cuboid-test"); /* gdcmgendir */
	an.Replace(gdcm::Tag(0x0020, 0x0010), "1");
	an.Replace(gdcm::Tag(0x0020, 0x000d), "1.2.826.0.1.3680043.2.1125.1");
	an.Replace(gdcm::Tag(0x0020, 0x000e), s->series_uid);
	if (s->description)
		an.Replace(gdcm::Tag(0x0008, 0x103e), s->description);
	if (s->series_number >= 0)
		an.Replace(gdcm::Tag(0x0020, 0x0011),
			   std::to_string(s->series_number).c_str());
	an.Replace(gdcm::Tag(0x0020, 0x0013),
		   std::to_string(s->instance).c_str());
	if (s->window_width > 0) {
		char b[64];
		snprintf(b, sizeof b, "%g", s->window_center);
		an.Replace(gdcm::Tag(0x0028, 0x1050), b);
		snprintf(b, sizeof b, "%g", s->window_width);
		an.Replace(gdcm::Tag(0x0028, 0x1051), b);
	}
	(void)ds;
	w.SetFileName(path);
	if (!w.Write()) {
		fprintf(stderr, "dicom_write: cannot write %s\n", path);
		return -1;
	}
	/* GDCM writes a 2-D image's origin with z 0: the position again. */
	gdcm::Reader r;
	r.SetFileName(path);
	if (!r.Read())
		return -1;
	gdcm::Attribute<0x0020, 0x0032> ipp;
	ipp.SetValues(s->ipp, 3);
	r.GetFile().GetDataSet().Replace(ipp.GetAsDataElement());
	gdcm::Writer w2;
	w2.SetFile(r.GetFile());
	w2.SetFileName(path);
	return w2.Write() ? 0 : -1;
}

extern "C" int dicom_set_us(const char *path, int group, int element,
			    unsigned value)
{
	gdcm::Reader r;
	r.SetFileName(path);
	if (!r.Read())
		return -1;
	gdcm::DataElement de(gdcm::Tag((uint16_t)group, (uint16_t)element));
	de.SetVR(gdcm::VR::US);
	uint16_t v = (uint16_t)value;
	de.SetByteValue((const char *)&v, 2);
	r.GetFile().GetDataSet().Replace(de);
	gdcm::Writer w;
	w.SetFile(r.GetFile());
	w.SetFileName(path);
	return w.Write() ? 0 : -1;
}
